"""The process exit codes of every ``fdir`` command and node (one definition)."""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Exit code of ``fdir`` commands and node processes (README, "Exit codes")."""

    OK = 0
    """Success."""
    FAILED = 1
    """The run failed (a node crashed or the run aborted); partial outputs are still written."""
    BAD_INPUT = 2
    """Bad input: nothing started (one line on stderr names the field and the fix)."""
    IDLE = 3
    """A node received nothing for its idle timeout (the sim is gone)."""
    INTERRUPTED = 130
    """SIGINT or SIGTERM: every child stopped and flushed; the summary says ``interrupted``."""

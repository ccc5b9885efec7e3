"""Writing the project's JSON files: strict JSON for outputs, written atomically.

Beside :mod:`swarm_fdir.jsonsafe` (the sanitiser, no I/O): every output file of a run (a node's
summary fragment, ``summary.json``, campaign records) goes through :func:`write_json_atomic`, and
every ``events.jsonl`` row through :func:`json_safe`. The pure model never writes files (an import
contract in ``pyproject.toml``), so this module sits above it in the layers.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import overload

from swarm_fdir.jsonsafe import to_jsonable

__all__ = ["json_safe", "write_json_atomic"]


@overload
def json_safe(value: dict) -> dict: ...
@overload
def json_safe(value: object) -> object: ...
def json_safe(value: object) -> object:
    """Strict-JSON data for outputs: non-finite floats become ``null`` (:mod:`swarm_fdir.jsonsafe`)."""
    return to_jsonable(value, non_finite="null")


def write_json_atomic(path: Path, obj: object, *, first: str | None = None) -> None:
    """Write JSON to ``path`` via a temp file and rename (a crash never leaves half a file).

    Keys are sorted, except that a top-level key ``first`` (if present) comes first (a run's
    ``tampered`` verdict, ``app.outputs``). The text is built in memory first; on any error (a
    full disk) the temp file is removed and the error raised, ``path`` left as it was."""
    safe = json_safe(obj)
    if first is not None and isinstance(safe, dict) and first in safe:
        head = json.dumps({first: safe[first]}, indent=2, sort_keys=True, allow_nan=False)
        rest = {k: v for k, v in safe.items() if k != first}
        tail = json.dumps(rest, indent=2, sort_keys=True, allow_nan=False)
        text = head[:-2] + ("," + tail[1:] if rest else "\n}") + "\n"
    else:
        text = json.dumps(safe, indent=2, sort_keys=True, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; outputs are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise

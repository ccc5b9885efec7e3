"""The base of every run event: a frozen, keyword-only record, one line of ``events.jsonl``.

A core appends events to its ``events`` list; the shell drains them after each step and writes
each as its :meth:`RunEvent.as_dict` (``wire.runtime.flush_core``), adding ``node`` and
``t_s``. A concrete event names its ``KIND`` and declares its fields; its JSON object is
``{"t_ns", "kind", <fields in declaration order>}``: the keys and values the events had as
dicts, so ``events.jsonl`` is unchanged. The detector's events (``ground.alarms.FdirEvent``) share the base and
write their own object. Pure: standard library only.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar


@dataclass(frozen=True, kw_only=True)
class RunEvent:
    """Something a core reports at ``t_ns`` (its own time of the event) [ns]."""

    KIND: ClassVar[str] = ""
    t_ns: int

    def as_dict(self) -> dict[str, Any]:
        """The event's JSON object: ``t_ns``, ``kind``, then the fields in declaration order."""
        out: dict[str, Any] = {"t_ns": self.t_ns, "kind": self.KIND}
        for f in fields(self):
            if f.name != "t_ns":
                out[f.name] = getattr(self, f.name)
        return out

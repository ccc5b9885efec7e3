"""The base of every run event: a frozen, keyword-only record, one line of ``events.jsonl``.

A core appends events to its ``events`` list; the shell drains them after each step and writes
each as its :meth:`RunEvent.as_dict` (``wire.runtime.flush_core``), adding ``node`` and
``t_s``. A concrete event names its kind in the class line (``class LinkUp(RunEvent,
kind="link_up")``: the subclass is made a frozen, keyword-only dataclass there, so it carries
no decorator of its own; a base without a kind is decorated as usual) and declares its
fields; its JSON object is
``{"t_ns", "kind", <fields in declaration order>}``: the keys and values the events had as
dicts, so ``events.jsonl`` is unchanged. The detector's events (``ground.alarms.FdirEvent``) share the base and
write their own object. Pure: standard library only.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar, dataclass_transform


@dataclass_transform(kw_only_default=True, frozen_default=True)
@dataclass(frozen=True, kw_only=True)
class RunEvent:
    """Something a core reports at ``t_ns`` (its own time of the event) [ns]."""

    KIND: ClassVar[str] = ""
    t_ns: int

    def __init_subclass__(cls, kind: str = "", **kwargs: Any) -> None:
        """With ``kind``: make the subclass a frozen, keyword-only dataclass whose ``KIND`` is
        ``kind``. Without (a base of other events, or an event written the older way with its own
        ``@dataclass(frozen=True, kw_only=True)`` and ``KIND``): leave the class as written."""
        super().__init_subclass__(**kwargs)
        if kind:
            cls.KIND = kind
            dataclass(frozen=True, kw_only=True)(cls)

    def as_dict(self) -> dict[str, Any]:
        """The event's JSON object: ``t_ns``, ``kind``, then the fields in declaration order."""
        out: dict[str, Any] = {"t_ns": self.t_ns, "kind": self.KIND}
        for f in fields(self):
            if f.name != "t_ns":
                out[f.name] = getattr(self, f.name)
        return out


@dataclass(frozen=True, kw_only=True)
class CommandEvent(RunEvent):
    """The base of the command channel's events (ground and agent side): command
    ``command_id`` of kind ``command`` for (or at) ``agent``; a subclass adds its own fields."""

    agent: int
    command_id: int
    command: str

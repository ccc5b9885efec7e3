"""The comms proxy's part of the Rerun recording: link state per pair, message counters, links in 3D.

The entity layout and the recorder base are ``swarm_fdir.wire.viz`` (the one definition)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from swarm_fdir.wire.telemetry import LinkState, Telemetry
from swarm_fdir.wire.viz import (
    LINKS_DELIVERED,
    LINKS_DOWN_3D,
    LINKS_DROPPED,
    LINKS_TO_GROUND,
    LINKS_UP,
    LINKS_UP_3D,
    Recorder,
    agent_color,
    comms_strip_entity,
)


def _link_name(link: str) -> str:
    """``agent-0->ground`` as an entity-path part (``agent-0_to_ground``: no escaping needed)."""
    return link.replace("->", "_to_")


LINK_UP_RGB = (40, 190, 80)
LINK_DOWN_RGBA = (200, 90, 90, 70)  # out of range: faint, thin (it carries nothing)
LINK_UP_RADIUS_M = 0.35
LINK_DOWN_RADIUS_M = 0.08
LINKS_EVERY_TICKS = 10
GROUND_ROW_UP = 0.7
GROUND_ROWS_EVERY_TICKS = 60
STRIP_SERIES = (
    ("sent", (120, 120, 120)),
    ("delivered", (26, 152, 80)),
    ("dropped", (214, 39, 40)),
    ("out_of_range", (253, 174, 97)),
)
"""The comms strip's series (name, colour): messages per window over an agent's links;
``out_of_range`` is the part of ``dropped`` the range gate took (the rest: random and burst
loss)."""


def agent_link_totals(counters: dict[str, dict[str, int]]) -> dict[str, dict[str, int]]:
    """Cumulative ``sent`` / ``delivered`` / ``dropped`` (range + random + burst) and
    ``out_of_range`` (range only) per agent node, summed over every directed link to or from it
    (``"agent-0->ground"`` counts for agent-0)."""
    out: dict[str, dict[str, int]] = {}
    for link, c in counters.items():
        dropped = c["dropped_range"] + c["dropped_random"] + c["dropped_burst"]
        for node in set(link.split("->")):
            if node.startswith("agent-"):
                tot = out.setdefault(node, dict.fromkeys([name for name, _ in STRIP_SERIES], 0))
                tot["sent"] += c["sent"]
                tot["delivered"] += c["delivered"]
                tot["dropped"] += dropped
                tot["out_of_range"] += c["dropped_range"]
    return out


def _ground_row(pair: str) -> int | None:
    """``3`` for the pair ``agent-3--ground``, else None."""
    a, _, b = pair.partition("--")
    if b == "ground" and a.startswith("agent-"):
        return int(a.split("-", 1)[1])
    return None


class CommsRecorder(Recorder):
    """Comms proxy: link state per pair, message counters per directed link, links in 3D.

    * ``links/up/<a>--<b>``: 1 while the pair is within the communication radius, 0 otherwise,
      logged when it changes (and at the first and last tick), drawn as a step;
    * ``links/delivered/<src>_to_<dst>`` and ``links/dropped/<src>_to_<dst>`` (range + random +
      burst): cumulative message counts, every ``COUNTERS_EVERY_TICKS`` ticks;
    * ``world/links/in_range`` (green, thick) and ``world/links/out_of_range`` (faint red, thin):
      one segment per pair;
    * ``links/agent/agent-<i>/{sent,delivered,dropped,out_of_range}``: the agent's comms strip
      (``out_of_range``: the part of ``dropped`` the range gate took), messages per
      window of ``window_s`` (the report interval: the detector's windows) over every link to or
      from it, logged at the window's end (a message sent in one window may be delivered in
      the next); with ``window_s = 0`` no strip.
    """

    def __init__(
        self,
        path: Path,
        recording_id: str,
        node: str,
        radius_m: float,
        live_url: str | None = None,
        window_s: float = 0.0,
    ) -> None:
        super().__init__(path, recording_id, node, live_url)
        self.radius_m = radius_m
        self.ticks = 0
        self._up: dict[str, float] = {}
        self._last_t_ns = 0
        self._window_ns = round(window_s * 1e9)
        self._strip_end_ns = self._window_ns
        self._strip_logged: dict[str, dict[str, int]] = {}  # totals at the last strip sample
        self._strip_now: dict[str, dict[str, int]] = {}  # totals at the last counters
        self._strip_now_t_ns = 0

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """:class:`LinkState` records: link up/down per pair, counters, the 3D links."""
        for rec in telemetry:
            if not isinstance(rec, LinkState):
                continue
            t_ns, ranges, pos, counters = rec.t_ns, rec.range_m, rec.pos_lvlh_m, rec.counters
            pairs = [(src, dst, dist) for (src, dst), dist in ranges.items() if src < dst]
            for src, dst, dist in pairs:  # one series per undirected pair
                self._link_state(f"{LINKS_UP}/{src}--{dst}", t_ns, float(dist <= self.radius_m))
            self._last_t_ns = t_ns
            if self.ticks % GROUND_ROWS_EVERY_TICKS == 0:  # so a cut or live view draws every row
                for entity, up in self._up.items():
                    row = _ground_row(entity.rsplit("/", 1)[1])
                    if row is not None:
                        self.scalar(
                            f"{LINKS_TO_GROUND}/agent-{row}", t_ns, row + GROUND_ROW_UP * up
                        )
            for link, c in (counters or {}).items():
                self.scalar(f"{LINKS_DELIVERED}/{_link_name(link)}", t_ns, c["delivered"])
                dropped = c["dropped_range"] + c["dropped_random"] + c["dropped_burst"]
                self.scalar(f"{LINKS_DROPPED}/{_link_name(link)}", t_ns, dropped)
            if counters:
                self._strip(t_ns, counters)
            shown = [p for p in pairs if p[0] in pos and p[1] in pos]
            if self.ticks % LINKS_EVERY_TICKS == 0 and shown:
                self.at(t_ns)
                near = [[pos[a], pos[b]] for a, b, d in shown if d <= self.radius_m]
                far = [[pos[a], pos[b]] for a, b, d in shown if d > self.radius_m]
                self.log(
                    LINKS_UP_3D,
                    rr.LineStrips3D(near, colors=[LINK_UP_RGB], radii=LINK_UP_RADIUS_M),
                )
                self.log(
                    LINKS_DOWN_3D,
                    rr.LineStrips3D(far, colors=[LINK_DOWN_RGBA], radii=LINK_DOWN_RADIUS_M),
                )
            self.ticks += 1

    def _strip(self, t_ns: int, counters: dict[str, dict[str, int]]) -> None:
        """Each agent's messages over the window just closed, once ``t_ns`` reaches its end."""
        if self._window_ns <= 0:
            return
        self._strip_now, self._strip_now_t_ns = agent_link_totals(counters), t_ns
        if t_ns >= self._strip_end_ns:
            self._log_strip(t_ns)
            while self._strip_end_ns <= t_ns:
                self._strip_end_ns += self._window_ns

    def _log_strip(self, t_ns: int) -> None:
        for node, totals in sorted(self._strip_now.items()):
            before = self._strip_logged.get(node)
            base = comms_strip_entity(int(node.split("-", 1)[1]))
            if before is None:  # the strip's first sample: its series' styles
                before = dict.fromkeys(totals, 0)
                for name, colour in STRIP_SERIES:
                    self.log(
                        f"{base}/{name}",
                        rr.SeriesLines(
                            colors=[colour], names=[name], interpolation_mode="StepBefore"
                        ),
                        static=True,
                    )
            for name, _ in STRIP_SERIES:
                self.scalar(f"{base}/{name}", t_ns, totals[name] - before[name])
            self._strip_logged[node] = dict(totals)

    def _link_state(self, entity: str, t_ns: int, up: float) -> None:
        pair = entity.rsplit("/", 1)[1]
        row = _ground_row(pair)
        if entity not in self._up:
            self.log(
                entity, rr.SeriesLines(interpolation_mode="StepAfter", names=[pair]), static=True
            )
            if row is not None:
                self.log(
                    f"{LINKS_TO_GROUND}/agent-{row}",
                    rr.SeriesLines(
                        interpolation_mode="StepAfter",
                        names=[f"agent-{row}"],
                        colors=[agent_color(row)],
                        widths=[2.0],
                    ),
                    static=True,
                )
        if self._up.get(entity) != up:
            self.scalar(entity, t_ns, up)
            if row is not None:
                self.scalar(f"{LINKS_TO_GROUND}/agent-{row}", t_ns, row + GROUND_ROW_UP * up)
            self._up[entity] = up

    def close(self) -> None:
        """Close every link-state step and the last strip window at the last tick, then flush
        and close."""
        if self._window_ns > 0 and self._strip_now and self._strip_now != self._strip_logged:
            self._log_strip(self._strip_now_t_ns)
        for entity, up in self._up.items():
            self.scalar(entity, self._last_t_ns, up)
            row = _ground_row(entity.rsplit("/", 1)[1])
            if row is not None:
                self.scalar(
                    f"{LINKS_TO_GROUND}/agent-{row}", self._last_t_ns, row + GROUND_ROW_UP * up
                )
        super().close()

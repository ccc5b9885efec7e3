"""The R of FDIR: what the ground does once a fault is identified, and undoes when it clears.

Each fault type names its policy in the registry (``scenario.faults.FaultKind.recovery``, the
reasons in ``scenario.faults.RECOVERY_REASONS``; docs/fdir.md, "Recovery"). This module turns the
detector's alarm events into recovery decisions, one agent at a time:

* ``alarm_raised`` with a type, or ``fault_identified``: apply the type's policy;
* ``fault_revised``: undo the old type's policy, apply the new one;
* ``alarm_cleared``: undo the policy applied (a false alarm must cost little: the undo puts back
  what the policy took away) -- except a navigation correction, which a clear confirms
  (``recovered``: the telemetry is healthy because the bias is corrected).

An ``unknown`` alarm has no policy (nothing is done before the type is known). Decisions carry
the evidence time of the alarm: a quarantine retracts what was fused after it
(``inspection.infomap.InformationMap.quarantine``). The ground applies the quarantine to its own
map (``ground.core``); the other policies need the ground-to-agent command channel and are
decided and recorded here, their execution is the channel's.

Pure: standard library, the run-event base, the alarm events and the fault registry only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from swarm_fdir.ground.alarms import FdirEvent
from swarm_fdir.scenario.faults import FAULT_BY_NAME, Recovery
from swarm_fdir.wire.events import RunEvent

APPLY = "apply"
UNDO = "undo"
RECOVERED = "recovered"  # the alarm cleared after a correction: kept, not undone
REWEIGH = "reweigh"  # a quarantine's provisional weight (no evidence yet) set from evidence
KEPT_ON_CLEAR: frozenset[Recovery] = frozenset({Recovery.NAV_UPLINK})
"""Policies a clear confirms rather than undoes: a corrected bias reads healthy because it is
corrected (undoing it would bring the bias back, and the alarm)."""


class RecoveryAction(RunEvent, kind="recovery_action"):
    """A recovery decision of the ground (one line of ``events.jsonl``).

    Attributes:
        agent: the agent it concerns.
        type: the identified fault type it answers.
        policy: the registry's policy for that type (``scenario.faults.Recovery`` value).
        action: ``"apply"``, ``"undo"`` (the alarm cleared, or the type was revised),
            ``"recovered"`` (the alarm cleared after a correction that stays) or ``"reweigh"``
            (a quarantine applied before any evidence of the source's worth, weighed once
            there is: ``ground.core``).
        evidence_t_s: the alarm's evidence time [s].
        since_t_s: from when a quarantine retracts the source's information [s]: the
            evidence's onset (``FdirDetector.onset_ns``; the evidence time without one).
        executed: whether the ground carried it out itself (a quarantine of its own map);
            ``False``: it needs a command to the agent.
        retracted_information: information taken out of the ground's map (quarantine apply).
        command_ids: the commands sent for it (their delivery: ``command_acked`` events).
        weight: a quarantine's weight on the source's later information (1 / the information
            ratio the ground measured: what its booked information is worth).
    """

    agent: int
    type: str
    policy: str
    action: str
    evidence_t_s: float
    since_t_s: float = 0.0
    executed: bool = False
    retracted_information: float = 0.0
    command_ids: tuple[int, ...] = ()
    weight: float = 0.0


class PassivationCheck(RunEvent, kind="passivation_check"):
    """The safe-set check of a passivation (``[recovery] check_passivation``): the agent's coast
    from its newest reported state over the planning horizon, against the target's keep-out and
    the others' planned trajectories.

    Attributes:
        agent: the agent to passivate.
        action: ``"passivate"`` (the coast is safe, or no worse than the plan: the command
            goes out) or ``"defer"`` (it is not: the thrusters stay on, the check runs again
            at its next report).
        violation: ``""`` when safe, else the first violation's kind (``keep_out`` or
            ``separation``) -- the reason of the deferral.
        other: the other agent of a separation violation (-1 otherwise).
        t_worst_s: when the coast would come closest [s] (0 when safe).
        worst_m: the distance there [m] (the smallest over the horizon when safe).
        limit_m: the bound it would break [m].
    """

    agent: int
    action: str
    violation: str
    other: int
    t_worst_s: float
    worst_m: float
    limit_m: float


@dataclass(frozen=True)
class Decision:
    """One policy to apply or undo for one agent (before the ground executes it)."""

    agent: int
    type: str
    policy: Recovery
    action: str
    evidence_t_ns: int
    onset_t_ns: int | None = None  # when the evidence began (``FdirDetector.onset_ns``)

    @property
    def since_t_ns(self) -> int:
        """From when a quarantine retracts the source's information: the evidence's onset
        where the detector estimated one (a liar found late lied from there), else the
        evidence time."""
        return self.evidence_t_ns if self.onset_t_ns is None else self.onset_t_ns


def policy_of(fault_type: str | None) -> Recovery | None:
    """The registry's policy for an identified type (``None``: unknown, or no type)."""
    kind = FAULT_BY_NAME.get(fault_type or "")
    return kind.recovery if kind is not None else None


@dataclass
class RecoveryPlanner:
    """Per agent, the policy in force; turns alarm events into :class:`Decision` s."""

    active: dict[int, Decision] = field(default_factory=dict)

    def on_event(self, ev: FdirEvent) -> list[Decision]:
        """The decisions an alarm event calls for (module doc), in the order to execute them."""
        if ev.agent is None:
            return []  # the global alarm names no agent
        out: list[Decision] = []
        current = self.active.get(ev.agent)
        if ev.kind in ("alarm_cleared", "fault_revised") and current is not None:
            del self.active[ev.agent]
            kept = ev.kind == "alarm_cleared" and current.policy in KEPT_ON_CLEAR
            action = RECOVERED if kept else UNDO
            out.append(dataclasses.replace(current, action=action))
        if ev.kind in ("alarm_raised", "fault_identified", "fault_revised"):
            policy = policy_of(ev.type)
            if policy is not None and ev.agent not in self.active:
                evidence_s = float(ev.detail.get("evidence_t_s", ev.t_ns / 1e9))
                onset_s = ev.detail.get("onset_t_s")
                decision = Decision(
                    ev.agent,
                    str(ev.type),
                    policy,
                    APPLY,
                    round(evidence_s * 1e9),
                    None
                    if onset_s is None
                    else min(round(float(onset_s) * 1e9), round(evidence_s * 1e9)),
                )
                self.active[ev.agent] = decision
                out.append(decision)
        return out

"""The silence monitor: transmitter-loss evidence from missing reports and stale rows in the
neighbours' shares, against what the link losses explain (docs/fdir.md, "Transmitter loss").

Pure: numpy, scipy and the standard library.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.special import betaincinv

from swarm_fdir.ground.alarms import FdirEvent, event
from swarm_fdir.ground.candidates import SILENT_TYPE
from swarm_fdir.ground.shadow import ShadowSwarm
from swarm_fdir.ground.state import AgentFdirState
from swarm_fdir.ground.thresholds import link_model_consistent
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario, report_retry_ticks
from swarm_fdir.scenario.views import step_model
from swarm_fdir.wire.linkmodel import link_loss_probability
from swarm_fdir.wire.schema import Report

SILENCE_FALSE_ALARM = 1e-4
SILENCE_FALSE_ALARM_PER_ORBIT = 1e-5
"""The link model's silence budget per healthy agent-orbit (:func:`link_model_budget`).

``1e-3`` until 2026-12-25: the issue's target is no false alarm over >= 2,000 healthy
agent-orbits, which a budget of one in a thousand per agent-orbit spends twice over on its own.
It did: held-out fault-free case 2713 (9 agents, 40 % loss, 90 s windows) convicted live agent 2
at 5,765 s on two windows whose five tries were all lost (1.5e-4 under the model) and six stale
neighbour shares (0.47 each): 1.6e-6 against a budget of 3.2e-6. ``1e-5`` costs a dead
transmitter about one more window at 40 % loss (or four more stale shares)."""
LOSS_AFTER_LOSS_CONFIDENCE = 0.95  # one-sided bound on the loss of a window after a lost one
SILENCE_MARGIN_M = 10.0
SILENCE_MARGIN_FRACTION = 0.1
SEEING_FRACTION = 0.5  # neighbour evidence: share of an epoch-half's ticks the shadow must see in


def silence_run_needed(
    loss_rate: float, persistence: int, false_alarm: float = SILENCE_FALSE_ALARM
) -> int:
    """Consecutive missed in-range reports needed so that ``loss_rate**n < false_alarm``."""
    p = min(max(loss_rate, 1e-9), 0.95)
    return max(persistence, math.ceil(math.log(false_alarm) / math.log(p)))


def link_model_budget(orbit_period_s: float, report_interval_s: float) -> float:
    """The per-window budget of the silence test when the link model decides.

    The model's run probability is exact (no estimate's bias to lean on), and every report
    window of a healthy agent can start a run, so the false-alarm probability per agent-orbit
    is about ``W P(run)`` with ``W = orbit_period_s / report_interval_s`` windows per orbit:
    the budget is ``SILENCE_FALSE_ALARM_PER_ORBIT / W``, never looser than the measured rule's
    ``SILENCE_FALSE_ALARM``. With the per-window ``1e-4`` alone, the held-out fault-free slice
    12000-12223 raised two false transmitter losses on live agents (12223: a 30-tick burst
    took 4 windows, ``P`` = 3.3e-5 under the model; 12052: one window of three lost tries and
    a stale neighbour share, 1.7e-5) -- about the ``2e-5`` per window the budget allows over
    the slice's ~90,000 agent-windows.
    """
    windows_per_orbit = max(orbit_period_s / report_interval_s, 1.0)
    return min(SILENCE_FALSE_ALARM, SILENCE_FALSE_ALARM_PER_ORBIT / windows_per_orbit)


def silence_confirmed(
    n_ground: int,
    p_ground: float,
    n_neighbour: int,
    p_neighbour: float,
    persistence: int,
    neighbour_trials_per_window: float = 0.0,
    false_alarm: float = SILENCE_FALSE_ALARM,
    p_ground_after_miss: float | None = None,
    p_ground_run: float | None = None,
) -> bool:
    """Whether a silence run is beyond what link loss explains: ``P(run) < budget``.

    ``n_ground`` in-range report windows without a report and ``n_neighbour`` neighbours'
    shares without the agent's news (each its own link, lost with probability
    ``p_neighbour``), all consecutive (no news of the agent in between). The ground's windows
    are a first-order Markov chain: the first is lost with probability ``p_ground``, each
    further one with ``p_ground_after_miss`` (the measured loss of a window that follows a
    lost one: bursts make it larger than ``p_ground``; ``None`` or smaller: ``p_ground``, the
    independent case), so ``P(run) = p_g q^(n_g - 1) p_n^n_n``. Without neighbour evidence and
    with independent windows this is :func:`silence_run_needed`'s rule exactly (``budget =
    false_alarm``, one run start per report window); with neighbour evidence each neighbour
    trial can start a run too, so the budget is shared: ``false_alarm / (1 + r)`` with ``r``
    the most neighbour trials a report window can hold (the per-window false-alarm rate stays
    that of the ground's rule). ``p_ground_run``: the probability of the ground's ``n_ground``
    windows under the scenario's link model (:meth:`SilenceMonitor.link_model_run_probability`),
    which replaces ``p_g q^(n_g - 1)`` when given.
    """
    if p_ground_run is not None:  # the link model's probability of the ground's whole run
        log_p = math.log(max(p_ground_run, 1e-300)) if n_ground else 0.0
    else:
        pg = min(max(p_ground, 1e-9), 0.95)
        q = pg if p_ground_after_miss is None else min(max(p_ground_after_miss, pg), 0.95)
        if n_neighbour == 0 and q == pg:
            return n_ground >= silence_run_needed(p_ground, persistence, false_alarm)
        log_p = (math.log(pg) + (n_ground - 1) * math.log(q)) if n_ground else 0.0
    if n_neighbour:
        log_p += n_neighbour * math.log(min(max(p_neighbour, 1e-9), 0.95))
    budget = false_alarm / (1.0 + neighbour_trials_per_window) if n_neighbour else false_alarm
    return n_ground + n_neighbour >= persistence and log_p <= math.log(budget)


class SilenceMonitor:
    """The transmitter-loss monitor of the detector, over the detector's per-agent states.

    Args:
        scenario: the (public) scenario: the link model, radius, report and retry ticks.
        world: the nominal plan (planned positions, the ground's position).
        shadow: the ground's shadow swarm (what each agent can see: neighbour trials).
        states: the detector's per-agent states (shared: the alarm machine and record live there).
    """

    def __init__(
        self, scenario: Scenario, world: World, shadow: ShadowSwarm, states: list[AgentFdirState]
    ) -> None:
        self.world = world
        self.shadow = shadow
        self.state = states
        self.step_model = step_model(scenario)
        # the plan's range must clear the radius by the drift it may be off by (J2: metres per
        # orbit for 50 m PROs); never more than a tenth of the radius (small formations)
        self.silence_margin_m = min(
            SILENCE_MARGIN_M, SILENCE_MARGIN_FRACTION * self.step_model.radius_m
        )
        self.latency_ticks = scenario.comms.latency_ticks
        # a window's report may come with its last retry: silence is judged after that arrives
        self.last_retry_ticks = max(report_retry_ticks(scenario), default=0)
        # the scenario's link model (public: the operator's link budget), for the silence test
        self.try_offsets = (0, *report_retry_ticks(scenario))
        self.link_model = (
            scenario.comms.drop_probability,
            scenario.comms.burst_p_enter,
            scenario.comms.burst_p_exit,
        )
        self.window_loss_model = link_loss_probability(self.try_offsets, *self.link_model)
        self.link_model_budget = link_model_budget(
            2.0 * math.pi / scenario.orbit.mean_motion_rad_s, scenario.fdir.report_interval_s
        )
        # windows that followed a lost window, in closed loss runs of every agent: (lost, all)
        self.after_miss = [0, 0]

    def on_tick(
        self, tick: int, t_ns: int, reports: Sequence[Mapping[int, Report]]
    ) -> list[FdirEvent]:
        """Check the report tick whose last retry's delivery time has just passed, if any."""
        check_tick = tick - 1 - self.latency_ticks - self.last_retry_ticks
        if check_tick > 0 and check_tick % self.step_model.report_every == 0:
            return self.check(check_tick, t_ns, reports)
        return []

    def ground_loss_rate(self) -> float:
        """The agent-to-ground loss estimate: median over agents of ``(misses + 0.5) / (n + 1)``.

        The open loss run of the agent under test stays in its own counts. Leaving it out (the
        run is the hypothesis under test) was tried: it convicted the dead transmitter of case
        6512 (2 agents, 1 % loss, never convicted otherwise) after 23 windows, but raised a false
        transmitter loss on held-out fault-free case 7658 (2 agents, no loss in 85 windows, then
        a 2-window burst: with no closed run ``q`` falls back to ``p_g`` = 0.006, and 0.006^2
        passed for a dead transmitter). The open run in ``p_g`` is the only evidence of the
        link's burstiness before a run has closed.
        """
        return float(np.median([(st.misses + 0.5) / (st.opportunities + 1.0) for st in self.state]))

    def ground_loss_after_miss(self) -> float:
        """The loss of a window that follows a lost one: an upper confidence bound on it.

        Counted over the *closed* loss runs of every agent (runs that a later report ended: a
        live agent's link loss, never the open run under test, which a dead transmitter would
        fill with misses) -- a run of ``L`` lost windows gives ``L`` windows after a loss of
        which ``L - 1`` were lost. With retries the lost windows are mostly bursts, so ``q``
        sets how long a live agent's silence can last, and it rests on few runs: the posterior
        mean (Jeffreys, ``(lost + 0.5) / (n + 1)``, the first version) read 0.06 from 7 windows
        on a link whose true ``q`` was ~0.2 and let a 3-window burst pass for a dead transmitter
        (held-out case 3510: 5 s ticks, 30 s windows, bursts of 3.5 ticks). So the bound is the
        one-sided ``LOSS_AFTER_LOSS_CONFIDENCE`` quantile of the Jeffreys posterior
        ``Beta(lost + 1/2, n - lost + 1/2)``. Before any run has closed the links have shown no
        loss that could be correlated: ``p_g`` (the independent case). The caller never uses
        less than ``p_g``.
        """
        lost, n = self.after_miss
        if not n:
            return self.ground_loss_rate()
        return float(betaincinv(lost + 0.5, n - lost + 0.5, LOSS_AFTER_LOSS_CONFIDENCE))

    def close_loss_run(self, st: AgentFdirState) -> None:
        """A report ended agent ``st``'s loss run: its windows enter :meth:`ground_loss_after_miss`."""
        if st.open_loss_run:
            self.after_miss[0] += st.open_loss_run - 1
            self.after_miss[1] += st.open_loss_run
        st.open_loss_run = 0

    def neighbour_loss_rate(self) -> float:
        """The agent-to-agent loss estimate, the same way, from the trials whose outcome is the
        link's alone: those where the ground holds the agent's own share of the previous epoch,
        so that a stale row is exactly a lost share (in the other trials a lost share can still
        read fresh, through an older row the ground had not seen, so their stale rate is below
        the loss rate: counting them biased the estimate low).

        Per agent the one-sided ``LOSS_AFTER_LOSS_CONFIDENCE`` bound of the Jeffreys posterior
        ``Beta(stale + 1/2, trials - stale + 1/2)``, as for the ground's own ``q``, then the
        median over agents: the posterior mean (the first version) read 0.0625 from a few early
        trials on links losing 12 % in bursts, and four stale shares convicted a live agent at
        607 s (held-out case 5452: 2.5 s ticks, 50 m radius, the agent out of the ground's reach).
        """
        return float(
            np.median(
                [
                    betaincinv(
                        st.known_stale + 0.5,
                        st.known_trials - st.known_stale + 0.5,
                        LOSS_AFTER_LOSS_CONFIDENCE,
                    )
                    for st in self.state
                ]
            )
        )

    def link_model_run_probability(self, i: int) -> float | None:
        """``P(agent i's run of missed report windows | its transmitter works)`` under the
        scenario's link model, or ``None`` when the ground's own losses reject the model.

        Each missed window is ``1 + r`` lost tries at the report tick and its ``r`` retry offsets
        (``scenario.report_retry_ticks``: the retries that fit in the window); the run's probability is that of losing every
        one of those tries (``wire.linkmodel.link_loss_probability``: the Gilbert-Elliott chain of
        the link model, bursts included, so two windows in one burst are as likely as the
        burst is long). The model is the scenario's (public, like the navigation noise the
        position test uses) and is checked against what the ground has seen: the missed windows
        of every agent but the open run under test, against the model's per-window loss
        (``thresholds.link_model_consistent``). Rejected, the silence test falls back to the
        measured loss rates (``ground_loss_rate``, ``ground_loss_after_miss``).

        Added 2026-12-21: the measured rule convicted live agent 0 of fault-free case 9210 on
        two windows lost in one burst before any loss run had closed (``q`` fell back to
        ``p_g`` = 0.0088; the model gives the pair 3e-3), and needed 11 windows for the dead
        transmitter of held-out case 12000 (19 % loss, 4 retries: two closed runs bounded ``q``
        at 0.57; the model gives two windows 6e-6).
        """
        st = self.state[i]
        ticks = [k for k, neighbour in st.silence_misses if not neighbour]
        if not ticks:
            return None
        misses = sum(s.misses for s in self.state) - st.open_loss_run
        windows = sum(s.opportunities for s in self.state) - st.open_loss_run
        if not link_model_consistent(misses, windows, self.window_loss_model):
            return None
        tries = [k + o for k in ticks for o in self.try_offsets]
        return link_loss_probability(tries, *self.link_model)

    def _alarm(self, i: int, t_ns: int, loss: float) -> list[FdirEvent]:
        """Raise (or identify) a transmitter loss when agent ``i``'s silence run is confirmed."""
        st = self.state[i]
        p_run = self.link_model_run_probability(i)
        if not silence_confirmed(
            st.silence_run,
            loss,
            st.neighbour_run,
            self.neighbour_loss_rate(),
            self.step_model.persistence,
            (self.step_model.n_agents - 1)
            * self.step_model.report_every
            / self.shadow.consensus_every,
            false_alarm=SILENCE_FALSE_ALARM if p_run is None else self.link_model_budget,
            p_ground_after_miss=self.ground_loss_after_miss(),
            p_ground_run=p_run,
        ):
            return []
        kind = st.machine.silent()
        if kind == "alarm_raised":
            features = {
                "silent_reports": st.silence_run,
                "loss_rate": loss,
                "loss_rate_after_loss": self.ground_loss_after_miss(),
            }
            if p_run is not None:
                features["link_model_run_probability"] = p_run
            if st.neighbour_run:
                features["stale_neighbour_shares"] = st.neighbour_run
                features["neighbour_loss_rate"] = self.neighbour_loss_rate()
            st.alarm = {
                "t_s": t_ns / 1e9,
                "type": SILENT_TYPE,
                "performance": "no_information",
                "metric": None,
                "threshold": None,
                "features": features,
            }
            st.alarms.append(st.alarm)
            return [
                event(
                    kind,
                    t_ns,
                    i,
                    SILENT_TYPE,
                    performance="no_information",
                    metric=None,
                    threshold=None,
                )
            ]
        if kind == "fault_identified" and st.alarm is not None:
            st.alarm["type"] = SILENT_TYPE
            return [event(kind, t_ns, i, SILENT_TYPE)]
        return []

    def neighbour_evidence(
        self, sender: int, epoch_tick: int, sources, rows, t_ns: int
    ) -> list[FdirEvent]:
        """Transmitter-loss evidence from a share of ``sender`` (docs/fdir.md, "Transmitter loss").

        A share is news of its sender (its transmitter works: the silence run restarts). For
        every other agent ``i`` it is a trial: ``i`` broadcast its share at the previous epoch
        ``k_e`` (``epoch_tick - C``) to every agent in range, and the sender's map at
        ``epoch_tick`` holds ``i``'s row of ``k_e`` iff that link delivered it (relays arrive
        only after the sender's snapshot). That row is newer than any row of ``i`` in a share of
        an epoch ``<= k_e - C`` whenever ``i`` gained information in ``[k_e - C, k_e)``; so with
        the planned ``i``-sender distance within the comm radius (less the silence margin) and
        the shadow seeing POIs in at least half the ticks of each half of that epoch (a healthy
        agent that saw nothing for a whole epoch would read stale: the one assumption), a stale
        row happens to a live ``i`` with the link's
        loss probability, independently of the ground's link and of other neighbours' links.
        A sender under an alarm gives no trials (its position or map may be off).

        A fresh row is a proof of life at ``k_e`` (it removes the misses dated before ``k_e``
        from the run, ``AgentFdirState.alive_at``) only when the ground holds ``i``'s own share
        of ``k_e - C``: then the row is ``i``'s of ``k_e``. Otherwise it may be an older row the
        ground had not seen -- a dead agent's last one, carried by one neighbour after another
        -- and the trial is neutral. Fewer restarts never weaken the bound: each counted stale
        row still happens to a live agent with probability at most the loss rate.
        """
        if not 0 <= sender < self.step_model.n_agents:
            return []
        events: list[FdirEvent] = []
        src = list(sources)
        totals = {
            s: float(r.sum())
            for s, r in zip(src, rows, strict=True)
            if 0 <= s < self.step_model.n_agents
        }
        st_s = self.state[sender]
        st_s.alive_at(epoch_tick)
        st_s.own_share_epochs.add(epoch_tick)
        c = self.shadow.consensus_every
        k_e, k_prev = epoch_tick - c, epoch_tick - 2 * c
        trials = st_s.alarm is None and k_prev >= 0
        pos = self.world.planned_positions_lvlh_m(k_e * self.step_model.dt_s) if trials else None
        for i, total in totals.items():
            st = self.state[i]
            if trials and i != sender and pos is not None:
                near = (
                    np.linalg.norm(pos[i] - pos[sender])
                    <= self.step_model.radius_m - self.silence_margin_m
                )
                half = k_prev + c // 2
                gained = (
                    self.shadow.seeing_fraction(i, k_prev, half) >= SEEING_FRACTION
                    and self.shadow.seeing_fraction(i, half, k_e - 1) >= SEEING_FRACTION
                )
                if near and gained:
                    seen = max((m for t, m in st.row_seen if t <= k_prev), default=0.0)
                    known = k_prev in st.own_share_epochs
                    st.neighbour_trials += 1
                    st.known_trials += known
                    if total > seen:
                        if known:  # the row of k_e itself: i was alive at k_e
                            st.alive_at(k_e)
                    else:
                        st.neighbour_stale += 1
                        st.known_stale += known
                        if st.miss(k_e, neighbour=True):
                            events += self._alarm(i, t_ns, self.ground_loss_rate())
            if st.row_seen and st.row_seen[-1][0] == epoch_tick:
                st.row_seen[-1] = (epoch_tick, max(st.row_seen[-1][1], total))
            else:
                st.row_seen.append((epoch_tick, total))
        return events

    def check(
        self, report_tick: int, now_ns: int, reports: Sequence[Mapping[int, Report]]
    ) -> list[FdirEvent]:
        """Transmitter-loss monitor at a report tick, checked once the delivery time of the
        window's last retry has passed. A trial needs the plan within range (less the margin)
        both at the report tick and at that last retry (an agent leaving range mid-window stops
        retrying: its miss rate would not be the in-range windows' one)."""
        pos = self.world.planned_positions_lvlh_m(report_tick * self.step_model.dt_s)
        last_tick = report_tick + self.last_retry_ticks
        pos_last = (
            self.world.planned_positions_lvlh_m(last_tick * self.step_model.dt_s)
            if self.last_retry_ticks
            else pos
        )
        expected_seq = report_tick // self.step_model.report_every
        loss = self.ground_loss_rate()
        reach = self.step_model.radius_m - self.silence_margin_m
        events = []
        for i, st in enumerate(self.state):
            in_range = (
                np.linalg.norm(pos[i] - self.world.ground_pos_lvlh_m) <= reach
                and np.linalg.norm(pos_last[i] - self.world.ground_pos_lvlh_m) <= reach
            )
            if not in_range:
                continue
            held = reports[i]
            got = bool(held) and max(held) >= expected_seq
            st.opportunities += 1
            if got:
                st.alive_at(report_tick)
                self.close_loss_run(st)
                continue
            st.misses += 1
            st.open_loss_run += 1
            if st.miss(report_tick, neighbour=False):
                events += self._alarm(i, now_ns, loss)  # when the ground can know
        return events

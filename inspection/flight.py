"""A planned flight: each agent's HCW trajectory from its start state through its impulses
(issue 33; docs/planning.md, "Flying the plan").

Between impulses the LVLH state follows the HCW state-transition matrix
(``orbits.hcw_stm``, Vallado eq. 6-66); an impulse adds to the velocity at its time (the state
at ``t_k`` includes impulse ``k``, as the sim applies a burn of tick ``k`` before that tick's
sensors). This is what the ground's shadow, nominal predictor and feature tests follow when the
swarm flies a plan (``World.flight``), and what the sim's truth flies up to the J2 perturbation
and the execution error. Pure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.inspection.orbits import hcw_stm


@dataclass(frozen=True, kw_only=True)
class AgentFlight:
    """One agent's planned trajectory: start state at ``start_t_s`` (0 unless restarted) and
    impulses at their times; before ``start_t_s`` the flight it was restarted from
    (``before``, :meth:`restarted`)."""

    start_lvlh: tuple[float, ...]  # (6,) [m, m/s]
    burn_times_s: tuple[float, ...] = ()
    burn_dv_lvlh_mps: tuple[tuple[float, float, float], ...] = ()
    start_t_s: float = 0.0
    before: AgentFlight | None = None
    # the cache of :meth:`anchors`: not an init field, so ``dataclasses.replace`` of a flight
    # starts an empty one (a shared list would hand the copy the original's anchors)
    _anchors: list[tuple[float, np.ndarray]] = field(
        default_factory=list, compare=False, init=False, repr=False
    )

    def anchors(self, n_rad_s: float) -> list[tuple[float, np.ndarray]]:
        """``(t, state just after the impulse at t)``, the start first (cached)."""
        if not self._anchors:
            state = np.asarray(self.start_lvlh, dtype=float)
            out = [(self.start_t_s, state)]
            t_prev = self.start_t_s
            for t, dv in zip(self.burn_times_s, self.burn_dv_lvlh_mps, strict=True):
                state = hcw_stm(n_rad_s, t - t_prev) @ state
                state = state + np.array([0.0, 0.0, 0.0, *dv])
                out.append((t, state))
                t_prev = t
            self._anchors.extend(out)
        return self._anchors

    def state_lvlh(self, n_rad_s: float, t_s: float) -> np.ndarray:
        """(6,) the planned state at ``t_s`` (>= 0)."""
        if self.before is not None and t_s < self.start_t_s:
            return self.before.state_lvlh(n_rad_s, t_s)
        anchors = self.anchors(n_rad_s)
        j = 0
        for i, (t, _) in enumerate(anchors):
            if t <= t_s:
                j = i
        t0, s0 = anchors[j]
        return hcw_stm(n_rad_s, t_s - t0) @ s0

    def positions_lvlh_m(self, n_rad_s: float, t_s: np.ndarray) -> np.ndarray:
        """(T, 3) the planned positions at the times ``t_s`` [s]: :meth:`state_lvlh` at every
        time, the state-transition matrices formed in one call."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        out = np.empty((t.shape[0], 3))
        early = t < self.start_t_s if self.before is not None else np.zeros(t.shape[0], bool)
        if self.before is not None and early.any():
            out[early] = self.before.positions_lvlh_m(n_rad_s, t[early])
        late = ~early
        anchors = self.anchors(n_rad_s)
        times = np.array([a for a, _ in anchors])
        states = np.stack([x for _, x in anchors])
        j = np.maximum(np.searchsorted(times, t[late], side="right") - 1, 0)
        phi = hcw_stm(n_rad_s, t[late] - times[j])
        out[late] = np.einsum("tij,tj->ti", phi[:, :3, :], states[j])
        return out

    @property
    def delta_v_mps(self) -> float:
        """The planned total delta-v [m/s]."""
        return float(sum(np.linalg.norm(dv) for dv in self.burn_dv_lvlh_mps))

    def replanned(
        self,
        from_t_s: float,
        burn_times_s: tuple[float, ...],
        burn_dv_lvlh_mps: tuple[tuple[float, float, float], ...],
    ) -> AgentFlight:
        """This flight up to ``from_t_s`` (its impulses before it), then the new impulses
        (all at or after ``from_t_s``): what an agent flies once it takes a re-plan."""
        keep = [j for j, t in enumerate(self.burn_times_s) if t < from_t_s]
        return AgentFlight(
            start_lvlh=self.start_lvlh,
            start_t_s=self.start_t_s,
            before=self.before,
            burn_times_s=tuple(self.burn_times_s[j] for j in keep) + tuple(burn_times_s),
            burn_dv_lvlh_mps=tuple(self.burn_dv_lvlh_mps[j] for j in keep)
            + tuple(burn_dv_lvlh_mps),
        )

    def restarted(
        self,
        from_t_s: float,
        state_lvlh: tuple[float, ...],
        burn_times_s: tuple[float, ...],
        burn_dv_lvlh_mps: tuple[tuple[float, float, float], ...],
    ) -> AgentFlight:
        """This flight before ``from_t_s``, then from ``state_lvlh`` at ``from_t_s`` through the
        new impulses (all at or after it): a station-keeping correction planned from the
        agent's measured state (``planning.station_keeping``). This flight's impulses after
        ``from_t_s`` are dropped, as :meth:`replanned` drops them."""
        return AgentFlight(
            start_lvlh=tuple(float(v) for v in state_lvlh),
            burn_times_s=tuple(burn_times_s),
            burn_dv_lvlh_mps=tuple(burn_dv_lvlh_mps),
            start_t_s=from_t_s,
            before=self,
        )


@dataclass(kw_only=True)
class Flight:
    """Every agent's planned trajectory (:class:`AgentFlight`, in id order).

    Not frozen: the ground adopts an agent's re-plan once the agent has acked it
    (:meth:`adopt`), and every holder of the ground's ``World`` (shadow, nominal predictor,
    feature tests) follows it from then on."""

    n_rad_s: float
    agents: tuple[AgentFlight, ...]

    def adopt(self, agent: int, flight: AgentFlight) -> None:
        """From now on ``agent`` flies ``flight`` (a re-plan it acked)."""
        self.agents = self.agents[:agent] + (flight,) + self.agents[agent + 1 :]

    def state_lvlh(self, agent: int, t_s: float) -> np.ndarray:
        """(6,) agent ``agent``'s planned state at ``t_s``."""
        return self.agents[agent].state_lvlh(self.n_rad_s, t_s)

    def positions_lvlh_m(self, t_s: float) -> np.ndarray:
        """(N, 3) every agent's planned position at ``t_s``."""
        return np.stack([a.state_lvlh(self.n_rad_s, t_s)[:3] for a in self.agents])


def execution_spread(
    flight: AgentFlight, n_rad_s: float, t_s: float, magnitude_sigma: float, direction_sigma: float
) -> tuple[float, float]:
    """``(position [m], velocity [m/s])`` 1-sigma per axis of the state error that the execution
    errors of the impulses fired by ``t_s`` leave (the largest eigenvalue of their covariance).

    Each impulse ``dv_k`` is taken with an isotropic per-axis error of
    ``|dv_k| max(s_m, s_d)`` (a magnitude error along it, a pointing error across it), propagated
    by the HCW state-transition matrix: ``P = sum_k Phi(t - t_k) B s_k^2 B^T Phi(t - t_k)^T``.
    """
    cov = np.zeros((6, 6))
    scale = max(magnitude_sigma, direction_sigma)
    for t_k, dv in zip(flight.burn_times_s, flight.burn_dv_lvlh_mps, strict=True):
        if t_k > t_s:
            break
        s = float(np.linalg.norm(dv)) * scale
        phi_b = hcw_stm(n_rad_s, t_s - t_k)[:, 3:]  # (6, 3): the response to a velocity change
        cov += s * s * phi_b @ phi_b.T
    pos = float(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0.0)))
    vel = float(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]).max(), 0.0)))
    return pos, vel

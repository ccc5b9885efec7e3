"""Escape burns: a passivated agent's coast kept out of the target's keep-out (issue 34, "Safe
set: zero violations in the truth with recovery on"; docs/fdir.md, "Escape burns").

A passivation is checked before it is sent (``planning.replan.passivation_violations``: the
coast from the agent's newest report), but the command takes time to arrive -- a re-send, a
pass out of range -- and until it executes the faulty thrusters keep firing: the coast the
agent really starts is not the one checked (suite case 21139: checked 21.6 m from the target,
a kick before the command executed sent it 3.4 m from it, inside the 11.9 m keep-out, 90 s
later; the ground's next report of it came 60 s after the execution, too late to command
anything). No check before the command can know that kick. What can be known is the coast
*after* the command executed: from then on the agent fires nothing, and its own navigation
states, every tick, fit one HCW coast. So the guard is **on board** (:class:`KeepOutGuard`,
run by the agent: ``agents.recovery``): it needs no link to the ground.

* **the coast**: the HCW state fitted to the agent's newest navigation states since the
  passivation (or its last escape) by generalised least squares under the navigation error
  (:func:`coast_fit`, ``planning.navfit``), with the fit's covariance propagated ahead
  (:func:`predicted_sigma3_m`);
* **the burn** (:func:`escape_burn`): the smallest impulse ``dv`` (min ``||dv||_2``, a
  second-order cone program, Clarabel) that keeps the coast ``clear_m`` from the target over a
  period, whenever in its firing window ``[F, L]`` it fires (the guard fires at once: ``F =
  L``). The keep-out ``|r(t)| >= R`` is not convex; its linearisation about a reference path,
  ``u(t) . (r0(t) + Phi_rv(t - f) dv) >= R`` (``u`` the unit vector to the reference), is a
  half-space inside it (``|r| >= u . r``), so every solution keeps the true constraint at every
  sample. About the coast itself the half-spaces of a path through the target point every way
  and admit no ``dv``; so the program starts from feasible guesses (an impulse along each axis,
  each way, and along the miss direction, scaled until it clears) and is re-linearised about
  each solution (sequential convex programming, :data:`SCP_ITERATIONS`; each iterate feasible,
  each no dearer). The separation from the other agents' planned paths is kept the same way
  where the path comes near them; infeasible with it, the keep-out alone is kept (the
  neighbours' detours, ``planning.avoidance``, keep clear of the escaped coast at its next
  report to the ground).

Pure: numpy, cvxpy and the inspection model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.inspection.orbits import hcw_stm, orbital_period_s
from swarm_fdir.planning.navfit import NavNoise, gls_fit, report_covariance
from swarm_fdir.planning.transfer import unit_rows

SCP_ITERATIONS = 3
"""Re-linearisations of the keep-out about the escape's own path (each iterate feasible)."""
FIRE_SAMPLES = 3
"""Firing times in ``[F, L]`` the escape is made safe for (``F``, the middle and ``L``)."""
FIT_STATES = 10
"""The newest navigation states the guard fits the coast to."""
MIN_ESCAPE_MPS = 1e-3
"""The smallest escape burn fired [m/s] (a thruster's impulse bit): a smaller one means the
coast already keeps the bound, its tube only is wide (the fit has few states yet)."""
CLEAR_AT_FIRE = 0.98
"""The escape's bound is at most this fraction of the coast's distance when the burn fires."""
TRUST_GROWTH = 2.0
"""How far the guard looks ahead: while the fit's predicted 3-sigma error stays within this
many times its value now (:class:`KeepOutGuard`)."""
OTHERS_SAMPLES = 241
"""Samples of the others' planned paths over the escape's interval (interpolated between)."""


@dataclass(frozen=True, kw_only=True)
class Approach:
    """The coast's closest approach to the target over the check's interval."""

    distance_m: float
    t_s: float


@dataclass(frozen=True, kw_only=True)
class Escape:
    """An escape burn: ``dv_lvlh_mps`` (3,) fired at a tick in ``[fire_s, last_s]``; the
    coast's closest approach to the target before (``before``) and, fired at ``fire_s``, after
    (``after_m``); ``separation_kept``: the separation constraints held (False: keep-out only,
    the separation program was infeasible); ``clear_m``: the distance it keeps."""

    dv_lvlh_mps: np.ndarray
    fire_s: float
    last_s: float
    before: Approach
    after_m: float
    separation_kept: bool
    clear_m: float


def coast_fit(
    reports: Sequence[tuple[np.ndarray, float]], t_fit_s: float, noise: NavNoise, n_rad_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(state (6,), covariance (6, 6))``: the HCW coast's state at ``t_fit_s`` fitted to
    navigation states ``[(state (6,), t_s), ...]`` of an agent firing nothing (``x(t_k) =
    Phi(t_k - t_fit) x``, Vallado eq. 6-66) by generalised least squares under their error
    (``planning.navfit``), and the fit's covariance (the inverse of its information). One
    state: its own, with its own error."""
    if not reports:
        raise ValueError("coast_fit needs at least one report")
    t = np.array([tk for _, tk in reports], dtype=float)
    phis = hcw_stm(n_rad_s, t - t_fit_s).reshape(-1, 6)
    y = np.concatenate([np.asarray(x, dtype=float).reshape(6) for x, _ in reports])
    x, info = gls_fit(phis, y, report_covariance(t, noise, n_rad_s))
    return np.asarray(x, dtype=float), np.linalg.inv(info)


def predicted_sigma3_m(cov: np.ndarray, n_rad_s: float, dt_s: np.ndarray) -> np.ndarray:
    """(T,) three times the RMS position error ``sqrt(trace(Phi_r P Phi_r^T))`` of a fitted
    coast (covariance ``P`` (6, 6)) propagated ``dt_s`` ahead (HCW, Vallado eq. 6-66): a
    radial error drifts along track by ``6 pi`` times itself per orbit, so the bound grows
    from the navigation error to tens of metres in a period."""
    phi_r = hcw_stm(n_rad_s, np.asarray(dt_s, dtype=float))[:, :3, :]
    var = np.einsum("tij,jk,tik->t", phi_r, cov, phi_r)
    return 3.0 * np.sqrt(np.maximum(var, 0.0))


def coast_lvlh_m(
    state: np.ndarray, t_state_s: float, n_rad_s: float, t_s: np.ndarray
) -> np.ndarray:
    """(T, 3) the HCW coast through ``state`` at ``t_state_s`` at times ``t_s`` (one array call)."""
    phi = hcw_stm(n_rad_s, np.asarray(t_s, dtype=float) - t_state_s)
    return np.einsum("tij,j->ti", phi[:, :3, :], np.asarray(state, dtype=float))


def closest_approach(pos_lvlh_m: np.ndarray, t_s: np.ndarray) -> Approach:
    """The smallest distance to the target (the LVLH origin) along a path and when."""
    d = np.linalg.norm(pos_lvlh_m, axis=1)
    i = int(np.argmin(d))
    return Approach(distance_m=float(d[i]), t_s=float(t_s[i]))


def escape_burn(
    state: np.ndarray,
    t_state_s: float,
    n_rad_s: float,
    *,
    fire_s: float,
    last_s: float,
    horizon_s: float,
    step_s: float,
    clear_m: float,
    others_lvlh_m: np.ndarray | None = None,
    others_t_s: np.ndarray | None = None,
    separation_m: float = 0.0,
) -> Escape | None:
    """The smallest impulse that keeps the coast through ``state`` (at ``t_state_s``) at least
    ``clear_m`` from the target over ``horizon_s`` after it fires, at any of
    :data:`FIRE_SAMPLES` times in ``[fire_s, last_s]`` (the module's program); None when no
    impulse up to :data:`MAX_ESCAPE_MPS` can (the coast enters ``clear_m`` before ``fire_s``).

    Args:
        state: (6,) the coast's LVLH state [m, m/s] at ``t_state_s`` [s].
        n_rad_s: the mean motion [rad/s].
        fire_s: the earliest time the burn can fire [s]; ``last_s``: the latest.
        horizon_s: how long after firing the keep-out is kept [s].
        step_s: the sampling step of the constraint [s] (the run's tick).
        clear_m: the distance from the target to keep [m].
        others_lvlh_m: (K, T, 3) the other agents' planned positions at ``others_t_s`` (T,),
            kept ``separation_m`` from where the path comes within twice that of them.
    """
    t = np.arange(fire_s, last_s + horizon_s + 0.5 * step_s, step_s)
    r0 = coast_lvlh_m(state, t_state_s, n_rad_s, t)
    before = closest_approach(r0, t)
    # the coast itself must stay clear until the burn fires: the window ends before it enters
    inside = np.nonzero(np.linalg.norm(r0, axis=1) < clear_m)[0]
    if inside.size and t[inside[0]] <= fire_s:
        return None
    if inside.size:
        last_s = min(last_s, float(t[inside[0]]) - step_s)
    last_s = max(last_s, fire_s)
    fires = np.unique(np.linspace(fire_s, last_s, FIRE_SAMPLES))
    program = _Program(
        r0=r0,
        responses=[_response(t, f, n_rad_s) for f in fires],
        windows=[(t > f) & (t <= f + horizon_s) for f in fires],
        clear_m=clear_m,
        others=_others_at(others_lvlh_m, others_t_s, t),
        separation_m=separation_m,
    )
    for with_separation in (True, False) if program.others is not None else (False,):
        dv = program.solve(with_separation)
        if dv is not None:
            after = r0 + program.responses[0] @ dv
            return Escape(
                dv_lvlh_mps=dv,
                fire_s=float(fire_s),
                last_s=float(last_s),
                before=before,
                after_m=float(np.linalg.norm(after, axis=1).min()),
                separation_kept=with_separation,
                clear_m=clear_m,
            )
    return None


MAX_ESCAPE_MPS = 2.0
"""The largest escape impulse searched [m/s] (an escape dearer than this is not found)."""
GUESS_MAGNITUDES = 48
"""Magnitudes per direction of the feasible starting guesses (geometric, 1 mm/s to the max)."""
GUESSES_REFINED = 2
"""The cheapest feasible guesses the convex program is started from."""


def _response(t_s: np.ndarray, fire_s: float, n_rad_s: float) -> np.ndarray:
    """(T, 3, 3) the position response at ``t_s`` to an impulse at ``fire_s`` (``Phi_rv``;
    zero before it)."""
    phi = hcw_stm(n_rad_s, np.maximum(t_s - fire_s, 0.0))[:, :3, 3:]
    return np.where((t_s >= fire_s)[:, None, None], phi, 0.0)


def _others_at(
    others_lvlh_m: np.ndarray | None, others_t_s: np.ndarray | None, t_s: np.ndarray
) -> np.ndarray | None:
    """(K, T, 3) the others' positions interpolated at ``t_s`` (None: no others)."""
    if others_lvlh_m is None or others_t_s is None or len(others_lvlh_m) == 0:
        return None
    src = np.asarray(others_lvlh_m, dtype=float)
    ts = np.asarray(others_t_s, dtype=float)
    return np.stack(
        [
            np.stack([np.interp(t_s, ts, src[k, :, a]) for a in range(3)], axis=1)
            for k in range(len(src))
        ]
    )


@dataclass(frozen=True, kw_only=True)
class _Program:
    """The escape program over sampled times: the coast ``r0`` (T, 3), per firing time its
    impulse response (T, 3, 3) and constrained window (T,), the keep-out's ``clear_m``, the
    others' positions (K, T, 3) and the separation to keep from them."""

    r0: np.ndarray
    responses: list[np.ndarray]
    windows: list[np.ndarray]
    clear_m: float
    others: np.ndarray | None
    separation_m: float

    def paths(self, dv: np.ndarray) -> list[np.ndarray]:
        """The positions (T, 3) with ``dv`` fired at each firing time."""
        return [self.r0 + resp @ dv for resp in self.responses]

    def slack_m(self, dv: np.ndarray, with_separation: bool) -> float:
        """The smallest margin of every constraint (>= 0: ``dv`` keeps them all)."""
        worst = np.inf
        for path, win in zip(self.paths(dv), self.windows, strict=True):
            worst = min(worst, float(np.linalg.norm(path[win], axis=1).min()) - self.clear_m)
            if with_separation and self.others is not None:
                rel = path[win][None] - self.others[:, win]
                worst = min(worst, float(np.linalg.norm(rel, axis=2).min()) - self.separation_m)
        return worst

    def solve(self, with_separation: bool) -> np.ndarray | None:
        """The cheapest escape found: feasible starting guesses (an impulse along each axis,
        each way, and along the coast's miss direction at its closest approach, at the
        smallest of :data:`GUESS_MAGNITUDES` magnitudes that keeps every constraint), the
        :data:`GUESSES_REFINED` cheapest refined by the convex program; None: no guess up to
        :data:`MAX_ESCAPE_MPS` is feasible."""
        if self.slack_m(np.zeros(3), with_separation) >= 0.0:
            return np.zeros(3)
        guesses = sorted(self._guesses(with_separation), key=lambda g: float(np.linalg.norm(g)))
        best = None
        for guess in guesses[:GUESSES_REFINED]:
            dv = self._refine(guess, with_separation)
            if best is None or np.linalg.norm(dv) < np.linalg.norm(best):
                best = dv
        return best

    def _guesses(self, with_separation: bool) -> list[np.ndarray]:
        """The feasible starting guesses (:meth:`solve`)."""
        d = np.linalg.norm(self.r0, axis=1)
        miss = unit_rows(self.r0[int(np.argmin(d))][None])[0]
        dirs = [*np.eye(3), *(-np.eye(3)), miss, -miss]
        out = []
        for e in dirs:
            for mag in np.geomspace(1e-3, MAX_ESCAPE_MPS, GUESS_MAGNITUDES):
                if self.slack_m(mag * e, with_separation) >= 0.0:
                    out.append(mag * e)
                    break
        return out

    def _refine(self, guess: np.ndarray, with_separation: bool) -> np.ndarray:
        """The convex program linearised about the path of ``guess``, re-linearised about each
        solution :data:`SCP_ITERATIONS` times; each iterate is feasible (the half-spaces are
        inside the constraints and hold the previous iterate), so the cheapest is returned."""
        import cvxpy as cp

        best = guess
        for _ in range(SCP_ITERATIONS):
            rows, rhs = self._halfspaces(best, with_separation)
            dv = cp.Variable(3)
            prob = cp.Problem(cp.Minimize(cp.norm(dv, 2)), [rows @ dv >= rhs])
            try:
                prob.solve(solver=cp.CLARABEL)  # type: ignore[no-untyped-call]
            except cp.error.SolverError:
                break
            if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or dv.value is None:
                break
            x = np.asarray(dv.value, dtype=float)
            if self.slack_m(x, with_separation) < 0.0:  # an inaccurate solve: keep the last
                break
            best = x
        return best

    def _halfspaces(
        self, about: np.ndarray, with_separation: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)``: ``A dv >= b`` the constraints linearised about the paths of ``about``:
        ``u . (r0 + Phi_rv dv) >= R`` with ``u`` the unit vector from the target (or from the
        other agent) to the reference path."""
        rows, rhs = [], []
        for ref, resp, win in zip(self.paths(about), self.responses, self.windows, strict=True):
            u = unit_rows(ref[win])
            rows.append(np.einsum("ti,tij->tj", u, resp[win]))
            rhs.append(self.clear_m - np.einsum("ti,ti->t", u, self.r0[win]))
            if not with_separation or self.others is None:
                continue
            for other in self.others:
                rel = ref[win] - other[win]
                near = np.linalg.norm(rel, axis=1) < 2.0 * self.separation_m
                if near.any():
                    w = unit_rows(rel[near])
                    rows.append(np.einsum("ti,tij->tj", w, resp[win][near]))
                    rel0 = (self.r0[win] - other[win])[near]
                    rhs.append(self.separation_m - np.einsum("ti,ti->t", w, rel0))
        return np.concatenate(rows), np.concatenate(rhs)


@dataclass(frozen=True, kw_only=True)
class Declined:
    """The coast comes ``before`` from the target (inside the trigger) and no escape burn can
    keep it out: ``why``."""

    before: Approach
    why: str


@dataclass(kw_only=True)
class KeepOutGuard:
    """A passivated agent's on-board keep-out guard (the module docstring): fed the agent's own
    navigation state every tick, it fits the coast since the passivation executed (or since
    its last escape fired) and decides an escape burn, fired ``burn_lead_ticks`` later (the
    step's actuation lead), when that coast's 3-sigma tube comes within ``keep_out +
    margin`` of the target: the agent needs no link to the ground to keep out of the target.

    * **look-ahead**: as far as the fit's predicted 3-sigma position error
      (:func:`predicted_sigma3_m`) stays within :data:`TRUST_GROWTH` times its value now --
      about 1,000 s at 0.5 m of Gauss-Markov navigation error (a sixth of a low orbit), far
      enough to escape with a small burn, near enough to trust (a period ahead the bound is
      tens of metres: every coast would trigger). An approach later than that is met as it
      comes nearer: the guard checks every tick.
    * **trigger**: ``min_t |r(t)| - 3 sigma(t) < keep_out + margin`` over the look-ahead
      (``margin``: the planner's ``[planning] margin_m``);
    * **clear**: the escape keeps ``keep_out + 2 margin + 3 sigma`` (at the look-ahead's
      end) over a period: it aims a margin past the trigger (hysteresis) -- but no farther
      than :data:`CLEAR_AT_FIRE` of the coast's distance when it fires (a coast already that
      near is kept where it is and out of the keep-out); nearer than the keep-out by then,
      declined;
    * a coast the agent's own plan (``own_plan``) flies as close is the plan's (a user's PRO
      table), not the passivation's, and is not escaped from.

    The others' planned paths (``planned``: run times -> (K, T, 3), from the agent's own copy
    of the plan) are kept ``separation_m`` from where the program allows."""

    n_rad_s: float
    dt_s: float
    keep_out_m: float
    margin_m: float
    separation_m: float
    noise: NavNoise
    burn_lead_ticks: int
    planned: Callable[[np.ndarray], np.ndarray | None] | None = None
    own_plan: Callable[[np.ndarray], np.ndarray] | None = None
    since_tick: int | None = None
    states: list[tuple[np.ndarray, float]] = field(default_factory=list)
    declined: bool = False

    @property
    def trigger_m(self) -> float:
        """The bound on the 3-sigma tube: the keep-out plus the margin."""
        return self.keep_out_m + self.margin_m

    def restart(self, tick: int) -> None:
        """The agent fires nothing from ``tick`` on (passivated, or past its escape): the coast
        is fitted to its states from then."""
        self.since_tick = tick
        self.states = []
        self.declined = False

    def stop(self) -> None:
        """Thrusters on again (the passivation undone): nothing to guard."""
        self.since_tick = None
        self.states = []

    def observe(self, state: np.ndarray, tick: int) -> Escape | Declined | None:
        """The agent's navigation state at ``tick``: an escape to fire at ``tick +
        burn_lead_ticks``, a decline (recorded once per approach), or None (clear, or not
        guarding)."""
        if self.since_tick is None or tick < self.since_tick:
            return None
        t_s = tick * self.dt_s
        self.states = [*self.states[-(FIT_STATES - 1) :], (np.asarray(state, dtype=float), t_s)]
        fit, cov = coast_fit(self.states, t_s, self.noise, self.n_rad_s)
        period = orbital_period_s(self.n_rad_s)
        t = np.arange(t_s, t_s + period + 0.5 * self.dt_s, self.dt_s)
        sig3 = predicted_sigma3_m(cov, self.n_rad_s, t - t_s)
        trusted = t[: max(2, int(np.argmax(sig3 > TRUST_GROWTH * sig3[0])) or len(t))]
        path = coast_lvlh_m(fit, t_s, self.n_rad_s, trusted)
        tube = np.linalg.norm(path, axis=1) - sig3[: len(trusted)]
        i = int(np.argmin(tube))
        before = Approach(distance_m=float(tube[i]), t_s=float(trusted[i]))
        if before.distance_m >= self.trigger_m or self._as_planned(path, trusted):
            self.declined = False
            return None
        fire_s = (tick + self.burn_lead_ticks) * self.dt_s
        # the bound to keep: a margin past the trigger, but no farther than the coast is when
        # the burn fires (the escape starts there: a bound beyond it admits no impulse)
        at_fire = float(np.linalg.norm(path[trusted <= fire_s + 1e-9], axis=1).min())
        clear = min(
            self.keep_out_m + 2.0 * self.margin_m + float(sig3[len(trusted) - 1]),
            CLEAR_AT_FIRE * at_fire,
        )
        t_others = np.linspace(fire_s, fire_s + period, OTHERS_SAMPLES)
        esc = (
            None
            if clear <= self.keep_out_m
            else escape_burn(
                fit,
                t_s,
                self.n_rad_s,
                fire_s=fire_s,
                last_s=fire_s,
                horizon_s=period,
                step_s=self.dt_s,
                clear_m=clear,
                others_lvlh_m=self.planned(t_others) if self.planned is not None else None,
                others_t_s=t_others,
                separation_m=self.separation_m,
            )
        )
        if esc is not None and float(np.linalg.norm(esc.dv_lvlh_mps)) < MIN_ESCAPE_MPS:
            return None  # the coast keeps the bound (its tube is wide, its path is clear)
        if esc is not None:
            self.restart(tick + self.burn_lead_ticks + 1)  # its coast after the burn
            return dataclasses.replace(esc, before=before, clear_m=clear)
        if self.declined:
            return None
        self.declined = True
        why = (
            f"the coast is {at_fire:.1f} m from the target when a burn can fire"
            if clear <= self.keep_out_m
            else f"no impulse up to {MAX_ESCAPE_MPS:.1f} m/s keeps {clear:.1f} m"
        )
        return Declined(before=before, why=why)

    def _as_planned(self, path: np.ndarray, t_s: np.ndarray) -> bool:
        """Whether the agent's own plan (``own_plan``: run times -> (T, 3)) comes as close to
        the target over ``t_s`` as the coast ``path``, within the margin: a PRO that the plan
        put that near is the plan's, not the passivation's (as the passivation's check,
        ``planning.replan.worse_than_plan``)."""
        if self.own_plan is None:
            return False
        planned = float(np.linalg.norm(self.own_plan(t_s), axis=1).min())
        return float(np.linalg.norm(path, axis=1).min()) >= planned - self.margin_m

"""Signatures and candidates: which fault types a report window's tests point at (docs/fdir.md).

Each feature test of ``ground.features`` is the signature of one fault type
(``scenario.faults``: ``FaultKind.signature``); a window's candidates are the types whose
signature it shows, in the order below (most specific first). The alarm machine
(``ground.alarms``) confirms a candidate that persists. Pure: standard library only.
"""

from __future__ import annotations

import math

from swarm_fdir.ground.alarms import WindowVerdict
from swarm_fdir.ground.state import Window
from swarm_fdir.scenario.faults import Signature, of_signature

SENSOR_TYPE = of_signature(Signature.SENSOR_RATIO).name
MOVING_OFFSET_TYPE = of_signature(Signature.MOVING_OFFSET).name
STILL_OFFSET_TYPE = of_signature(Signature.STILL_OFFSET).name
POINTING_TYPE = of_signature(Signature.POINTING).name
CLAIM_TYPE = of_signature(Signature.INFLATED_CLAIM).name
SILENT_TYPE = of_signature(Signature.SILENCE).name
"""The fault type each detector test identifies (``scenario.faults``)."""


PROOFS = frozenset({"share_claim", "count_claim", "poi_claim"})
"""Window features that prove an impossible claim (``ground.sharecheck``): the share check's,
and with ``fdir.claim_proofs = "geometry"`` the camera-cone image cap's and the per-POI
information cap's."""


def window_candidates(f: dict[str, float]) -> tuple[str, ...]:
    """Fault types whose signature this window shows (most specific first)."""
    out = []
    if abs(math.log(max(f["sensor_ratio"], 1e-12))) > f["sensor_log_thr"]:
        out.append(SENSOR_TYPE)
    moved = f["pos_step_m"] > f.get("pos_step_thr_m", math.inf)
    if f["vel_dev_mps"] > f["vel_thr_mps"] or (f["pos_dev_m"] > f["pos_thr_m"] and moved):
        out.append(MOVING_OFFSET_TYPE)  # the offset moves: a velocity error propagating
    elif f["pos_dev_m"] > f["pos_thr_m"] or f.get("kin_drift_m", 0.0) > f.get("kin_thr_m", 1.0):
        # a still offset with the velocity on the PRO: a bias; or a position that drifts
        # without its velocity (fdir.drift_test = "kinematic"): a growing bias
        out.append(STILL_OFFSET_TYPE)
    if f["pointing_err_rad"] > f["pointing_thr_rad"]:
        out.append(POINTING_TYPE)
    if f.get("range_claim_m", math.inf) < f.get("range_floor_m", -math.inf):
        out.append(CLAIM_TYPE)  # images claimed closer than the camera can be
    # The psi ratio is no signature on its own: it types a persisting "improved" H test
    # (:func:`unexplained_gain`, read by the alarm machine). As a candidate by itself it detected none of 30
    # held-out liar runs (seeds 7600-7702) that the other tests missed -- identical
    # results with and without it -- and made 3 of the 7 false alarms of 200 held-out
    # fault-free runs (7176, 7331, 7468: healthy agents that saw other POIs than their
    # shadow for a window or two; the ratio's pool mixes the early, near-uniform psi
    # with the later spread).
    return tuple(out)


def unexplained_gain(
    features: dict[str, float], candidates: tuple[str, ...], performance: str
) -> bool:
    """Whether an "improved" window's excess information has no explanation but the report.

    A spurious report's signature for the alarm machine (``AgentAlarms.step``: a persisting H
    test with no confirmed type is then typed ``spurious_report``, not ``unknown``). The window
    is "improved" (the agent reports more than the shadow predicts) and either

    * its psi ratio is above its calibrated threshold (the scaled liar: the report gains
      information per unit of booked gain that the geometry does not give), or
    * no telemetry test fired in it (``candidates`` empty): its navigation state is on its PRO,
      its attitude on the slew model, its sigma matches its ranges and its images are no closer
      than its camera can be -- so the geometry the ground has verified, within the visibility
      band's position tolerance, cannot produce the excess (the exceedance is measured from the
      band's nearest point). The consistent liar (``mode = "consistent"``) inflates everything it
      books in step and keeps every ratio healthy; this is what is left of it. The paper's
      attack I (an orbit fault) also improves ``H`` but shows the orbit signature, which is
      confirmed first.

    Added 2026-12-21 (held-out case 11017, a x2.6 consistent liar typed ``unknown`` for 23
    windows). It changes no alarm's time, only the type of alarms the H test raises: a
    persisting exceedance raises an alarm either way.
    """
    if performance != "improved":
        return False
    return features["psi_ratio"] > features.get("psi_thr", math.inf) or not candidates


def window_verdict(w: Window) -> WindowVerdict:
    """What window ``w`` says to the alarm machine (``ground.alarms.WindowVerdict``)."""
    f = w.features
    return WindowVerdict(
        anchored=bool(f["anchored"]),
        # exceeded: more than tau from every prediction of the visibility band (band_metric)
        exceeded=(
            w.metric is not None
            and w.metric > w.threshold
            and f.get("band_metric", w.metric) > w.threshold
        )
        or "seq_exceeded" in f,  # the task-aware sequential test (ground.sequential)
        candidates=w.candidates,
        position_ok=f.get("pos_dev_m", 0.0) < f.get("pos_thr_m", math.inf),
        proven=(CLAIM_TYPE,) if PROOFS & f.keys() else (),
        direction={"improved": 1, "deteriorating": -1}.get(w.performance, 0),
    )

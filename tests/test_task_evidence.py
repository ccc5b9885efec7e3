"""The evidence switch (``fdir.evidence = "task"``) and the task-aware sequential test
(``ground.sequential``), issue 36."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.ground.sequential import DRIFT, LIMIT, Cusum, tail_p_value
from swarm_fdir.scenario import FaultSpec, load_scenario
from tests.e2e_util import SHORT


def test_tail_p_value_is_conservative_and_never_zero() -> None:
    pool = sorted([0.1, 0.2, 0.3, 0.4])
    assert tail_p_value(pool, 0.05) == 1.0
    assert tail_p_value(pool, 0.3) == pytest.approx(3 / 5)
    assert tail_p_value(pool, 9.0) == pytest.approx(1 / 5)


def test_cusum_holds_on_uniform_p_values_and_crosses_on_small_ones() -> None:
    rng = np.random.default_rng(4)
    c = Cusum()
    assert not any(
        c.step(float(p), int(d))
        for p, d in zip(rng.uniform(size=20_000), rng.choice([-1, 1], size=20_000), strict=True)
    )
    c.reset()
    steps = [c.step(1 / 200, -1) for _ in range(10)]
    first = steps.index(True) + 1
    assert first == math.floor(LIMIT / (math.log(200) - DRIFT)) + 1
    assert not c.step(1 / 200, 1) or c.s[1] > LIMIT  # the other side starts from 0


def _alarms(fault: FaultSpec | None, evidence: str, tmp_path) -> list[tuple[int, str]]:
    s = load_scenario(SHORT, overrides={"fdir.evidence": evidence, "time.duration_s": 300.0})
    s = dataclasses.replace(s, faults=(fault,) if fault else ())
    r = run_in_process(s, tmp_path)
    det = r.cores["ground"].detector  # type: ignore[attr-defined]
    assert det.task_mode == (evidence == "task")
    return [(i, a["type"]) for i, st in enumerate(det.state) for a in st.alarms]


def test_task_evidence_still_proves_a_scaled_liar_from_h_and_shares_alone(tmp_path) -> None:
    liar = FaultSpec(
        agent=0, type="spurious_report", start_s=60.0, duration_s=math.inf, magnitude=3.0
    )
    assert _alarms(liar, "task", tmp_path / "a") == [(0, "spurious_report")]


def test_task_evidence_does_not_see_a_nav_bias_that_full_evidence_does(tmp_path) -> None:
    bias = FaultSpec(agent=0, type="nav_sensor", start_s=60.0, duration_s=math.inf, magnitude=10.0)
    assert _alarms(bias, "full", tmp_path / "a") == [(0, "nav_sensor")]
    assert _alarms(bias, "task", tmp_path / "b") == []

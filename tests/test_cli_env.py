"""Process environment the ``fdir`` entry point sets up before numpy loads."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from swarm_fdir.app.cli import BLAS_THREAD_VARS, one_blas_thread


def test_one_blas_thread_defaults_every_variable_and_keeps_the_users() -> None:
    env = {"OMP_NUM_THREADS": "4"}
    one_blas_thread(env)
    assert env["OPENBLAS_NUM_THREADS"] == "1" and env["MKL_NUM_THREADS"] == "1"
    assert env["OMP_NUM_THREADS"] == "4"  # the user's choice wins
    assert set(BLAS_THREAD_VARS) <= set(env)


def test_the_entry_point_sets_it_before_numpy_loads() -> None:
    """``fdir`` imports nothing heavy before ``main`` runs, so the setting reaches OpenBLAS."""
    code = (
        "import os, sys; import swarm_fdir.app.cli as c; "
        "assert 'numpy' not in sys.modules, 'numpy imported before main'; "
        "c.one_blas_thread(os.environ); import numpy; print(os.environ['OPENBLAS_NUM_THREADS'])"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k not in BLAS_THREAD_VARS}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.strip() == "1"


def test_set_reads_toml_values_and_bare_strings() -> None:
    """``fdir run --set KEY=VALUE``: the value as TOML, a bare word as a string."""
    import math

    from swarm_fdir.app.options import scenario_override

    assert scenario_override("comms.drop_probability=0.3") == ("comms.drop_probability", 0.3)
    assert scenario_override(" fdir.persistence = 3 ") == ("fdir.persistence", 3)
    key, value = scenario_override("comms.radius_m=inf")
    assert key == "comms.radius_m" and math.isinf(value)  # type: ignore[arg-type]
    assert scenario_override("target.mesh=builtin:cube") == ("target.mesh", "builtin:cube")
    assert scenario_override('name="x=y"') == ("name", "x=y")  # the first '=' splits
    for bad in ("x", "=1", "a..b=1", "a.b="):
        with pytest.raises(argparse.ArgumentTypeError, match="KEY=VALUE"):
            scenario_override(bad)

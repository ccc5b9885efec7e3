"""Process environment the ``fdir`` entry point sets up before numpy loads."""

from __future__ import annotations

import subprocess
import sys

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

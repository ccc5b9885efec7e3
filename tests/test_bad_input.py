"""Issue 35 #6: every bad scenario or mesh file gets exit 2 and one line naming the key or the
file's problem (before: RecursionError and ValueError tracebacks, "ModuleNotFoundError:
charset_normalizer", "/dev/zero: no such file", a NaN vertex dropped silently, reading
``/dev/zero`` as a scenario forever, 3e11 ticks accepted)."""

from __future__ import annotations

import random
import re
import struct
from pathlib import Path

import pytest

from swarm_fdir.app.cli import main
from tests.e2e_util import SHORT

_TETRA = [
    ((0, 0, 0), (1, 0, 0), (0, 1, 0)),
    ((0, 0, 0), (0, 1, 0), (0, 0, 1)),
    ((0, 0, 0), (1, 0, 0), (0, 0, 1)),
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
]


def _stl(path: Path, tris, count: int | None = None) -> Path:
    with path.open("wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tris) if count is None else count))
        for tri in tris:
            f.write(struct.pack("<3f", 0, 0, 1))
            for v in tri:
                f.write(struct.pack("<3f", *v))
            f.write(b"\0\0")
    return path


def _mesh_file(kind: str, d: Path) -> str:
    if kind == "count_lying_stl":
        return str(_stl(d / "m.stl", _TETRA, count=10**9))
    if kind == "random_stl":
        rng = random.Random(1)
        (d / "m.stl").write_bytes(bytes(rng.getrandbits(8) for _ in range(5000)))
        return str(d / "m.stl")
    if kind == "nan_vertex":
        return str(_stl(d / "m.stl", [((float("nan"), 0, 0), (1, 0, 0), (0, 1, 0)), *_TETRA]))
    if kind == "huge_vertex":
        obj = "v 1e300 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 1\nf 1 2 3\nf 1 2 4\nf 2 3 4\nf 1 3 4\n"
        (d / "m.obj").write_text(obj)
        return str(d / "m.obj")
    if kind == "dev_zero":
        return "/dev/zero"
    if kind == "directory":
        return str(d)
    raise AssertionError(kind)


def _run(capsys, scenario: Path, out: Path) -> tuple[int, list[str]]:
    rc = main(["run", "--in-process", "--no-viz", "--quiet", "--out", str(out), str(scenario)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return rc, err


MESH_PROBLEMS = {
    "count_lying_stl": "header says 1000000000 triangles",
    "random_stl": "corrupt binary STL",
    "nan_vertex": "NaN or infinite",
    "huge_vertex": "1e+300 m",
    "dev_zero": "not a regular file",
    "directory": "not a regular file",
}


@pytest.mark.parametrize("kind", sorted(MESH_PROBLEMS))
def test_a_bad_mesh_is_exit_2_and_one_line(capsys, tmp_path, kind) -> None:
    mesh = _mesh_file(kind, tmp_path)
    text = SHORT.read_text().replace('mesh = "builtin:satellite"', f'mesh = "{mesh}"')
    assert mesh in text
    (tmp_path / "s.toml").write_text(text)
    rc, err = _run(capsys, tmp_path / "s.toml", tmp_path / "out")
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("fdir: target.mesh = ")
    assert MESH_PROBLEMS[kind] in err[0]


def test_a_good_stl_still_loads() -> None:
    import tempfile

    from swarm_fdir.inspection.target import load_mesh

    with tempfile.TemporaryDirectory() as d:
        mesh = load_mesh(_stl(Path(d) / "t.stl", _TETRA))
    assert len(mesh.faces) == 4 and mesh.area > 0


def test_deep_nesting_special_files_and_too_many_ticks(capsys, tmp_path) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text(SHORT.read_text() + "\n[extra]\nx = " + "[" * 50_000 + "]" * 50_000 + "\n")
    rc, err = _run(capsys, deep, tmp_path / "o1")
    assert rc == 2 and len(err) == 1 and "nested too deeply" in err[0]
    for special in ("/dev/zero", str(tmp_path)):
        rc, err = _run(capsys, Path(special), tmp_path / "o2")
        assert rc == 2 and len(err) == 1 and "not a regular file" in err[0]
    fine = tmp_path / "dt.toml"
    fine.write_text(re.sub(r"dt_s = [^\n]*", "dt_s = 1e-9", SHORT.read_text(), count=1))
    rc, err = _run(capsys, fine, tmp_path / "o3")
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("fdir: time.dt_s = 1e-09: the run would have 3e+11 ticks")


def test_a_fifo_or_a_resolved_scenario_from_a_device_is_refused(capsys, tmp_path) -> None:
    """Attacks of our own: a FIFO as the scenario (reading it would block forever) and a
    ``.json`` resolved scenario that is a device."""
    import os

    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    rc, err = _run(capsys, fifo, tmp_path / "o1")
    assert rc == 2 and len(err) == 1 and "not a regular file" in err[0]
    dev = tmp_path / "dev.json"
    dev.symlink_to("/dev/zero")
    rc, err = _run(capsys, dev, tmp_path / "o2")
    assert rc == 2 and len(err) == 1 and "not a regular file" in err[0]

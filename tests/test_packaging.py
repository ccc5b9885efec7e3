"""One import namespace: the wheel holds exactly ``swarm_fdir``; no module of ours is importable
under two names; the layers contract catches a violation; the type checker passes."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MAPPED = ("agents", "ground", "sim", "comms", "inspection", "planning")


def _tool(name: str) -> str:
    path = BIN / name
    return str(path) if path.exists() else (shutil.which(name) or name)


def _sources() -> list[Path]:
    """Every Python file of the checkout once (the symlinked folders at their real path)."""
    skip = {".venv", "runs", ".git", "build"}
    return [p for p in ROOT.rglob("*.py") if not skip & set(p.relative_to(ROOT).parts)]


def test_the_mapped_folders_are_relative_symlinks() -> None:
    for name in MAPPED:
        link = ROOT / "swarm_fdir" / name
        assert link.is_symlink() and Path(link.readlink()) == Path("..") / name
        assert (link / "__init__.py").is_file()


def test_no_source_imports_a_bare_top_level_name() -> None:
    """Every import of our code goes through ``swarm_fdir`` (else a module loads twice)."""
    bad = []
    for path in _sources():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            bad += [
                f"{path.relative_to(ROOT)}:{node.lineno} {n}"
                for n in names
                if n.split(".")[0] in MAPPED
            ]
    assert not bad, bad


def test_no_module_of_ours_is_loaded_under_two_names() -> None:
    """Import everything, then: every loaded module whose file is in this checkout is named
    ``swarm_fdir.*`` (or is a test/bench helper)."""
    code = textwrap.dedent(
        """
        import importlib, pkgutil, sys, pathlib, json
        import swarm_fdir
        root = pathlib.Path(swarm_fdir.__file__).resolve().parents[1]
        for m in pkgutil.walk_packages(swarm_fdir.__path__, "swarm_fdir."):
            if not m.name.endswith("__main__"):
                importlib.import_module(m.name)
        seen = {}
        for name, mod in list(sys.modules.items()):
            f = getattr(mod, "__file__", None)
            path = pathlib.Path(f).resolve() if f else None
            venv = pathlib.Path(sys.prefix).resolve()
            if path and path.is_relative_to(root) and not path.is_relative_to(venv):
                seen.setdefault(str(path), []).append(name)
        print(json.dumps(seen))
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert proc.returncode == 0, proc.stderr
    import json

    seen = json.loads(proc.stdout)
    assert len(seen) > 50
    assert all(len(names) == 1 and names[0].startswith("swarm_fdir") for names in seen.values()), {
        f: n for f, n in seen.items() if len(n) != 1 or not n[0].startswith("swarm_fdir")
    }


@pytest.mark.slow
def test_the_wheel_has_one_top_level_name(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    (wheel,) = tmp_path.glob("swarm_fdir-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"swarm_fdir"}
    for sub in (*MAPPED, "app", "studies", "scenario"):
        assert f"swarm_fdir/{sub}/__init__.py" in names
    assert "swarm_fdir/agents/node.py" in names and "swarm_fdir/ground/fdir.py" in names


def test_layers_contract_catches_an_upward_import(tmp_path: Path) -> None:
    """A copy of the tree with one upward import (inspection -> ground) breaks the contract."""
    copy = tmp_path / "tree"
    shutil.copytree(
        ROOT, copy, symlinks=True, ignore=shutil.ignore_patterns(".venv", "runs", ".git", "*.rrd")
    )
    target = copy / "inspection" / "pointing.py"
    target.write_text(
        target.read_text() + "\nfrom swarm_fdir.ground import core as _upward  # noqa\n"
    )
    proc = subprocess.run(
        [_tool("lint-imports")],
        cwd=copy,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(copy), "PATH": str(BIN)},
    )
    assert proc.returncode != 0
    assert "swarm_fdir.inspection is not allowed to import swarm_fdir.ground" in proc.stdout


def test_type_checker_passes() -> None:
    proc = subprocess.run([_tool("mypy")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_no_import_cycle_between_modules() -> None:
    """No module imports itself back through others, at module level or inside a function
    (grimp sees both), anywhere in the namespace."""
    import grimp

    graph = grimp.build_graph("swarm_fdir")
    ours = {m for m in graph.modules if m.startswith("swarm_fdir")}
    edges = {
        m: {
            d
            for d in graph.find_modules_directly_imported_by(m)
            if d in ours and not m.startswith(d + ".")  # a module importing its own package's face
        }
        for m in ours
    }
    cycles, state = [], {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(edges[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d) :] + [d])
            elif d not in state:
                visit(d, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(ours):
        if m not in state:
            visit(m, [])
    assert not cycles, cycles[:5]


def test_optional_commands_name_their_extra_when_it_is_missing(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    """Without ``distributed`` or ``cryptography`` installed, ``fdir campaign --cluster`` and
    ``fdir certs`` exit 2 with one line naming the extra to install (no traceback)."""
    from swarm_fdir.app import cli

    campaign = tmp_path / "c.toml"
    campaign.write_text(f'base = "{ROOT / "scenarios" / "short.toml"}"\nseed = 1\nseeds = 1\n')
    monkeypatch.setitem(sys.modules, "distributed", None)  # import raises ImportError
    code = cli.main(
        ["campaign", str(campaign), "--out", str(tmp_path / "o"), "--cluster", "tcp://127.0.0.1:1"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1] == (
        "fdir: fdir campaign --cluster needs the optional dependency 'distributed': "
        "pip install 'swarm-fdir[cluster]'"
    )
    for name in [m for m in sys.modules if m == "cryptography" or m.startswith("cryptography.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "cryptography", None)
    code = cli.main(["certs", str(tmp_path / "certs")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "pip install 'swarm-fdir[secure]'" in err[-1]

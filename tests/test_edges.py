"""Clean edges a newcomer meets first: the API in its own words, its names in ``dir()``, and no
warning from the recording on a normal run (the flagged shell of an alarm)."""

from __future__ import annotations

import warnings

import pytest

import swarm_fdir
from swarm_fdir.app.api import api_words
from tests.e2e_util import SHORT


def test_the_lazy_api_names_are_in_dir() -> None:
    names = dir(swarm_fdir)
    for name in swarm_fdir.__all__:
        assert name in names
        assert getattr(swarm_fdir, name) is not None
    assert "run" in names and "load_scenario" in names


def test_api_errors_speak_of_keyword_arguments() -> None:
    text = api_words("--out runs/x: holds a previous run; add --force to overwrite it")
    assert text == "out=runs/x: holds a previous run; add force=True to overwrite it"
    assert api_words("--agents-per-process 0: give a whole number") == (
        "agents_per_process=0: give a whole number"
    )
    assert api_words("--set a.b=1 is not a flag here") == "--set a.b=1 is not a flag here"


def test_a_second_run_into_the_same_out_says_force_true(tmp_path) -> None:
    out = tmp_path / "r"
    short = swarm_fdir.load_scenario(SHORT, overrides={"time.duration_s": 60.0})
    assert swarm_fdir.run(short, out=out, in_process=True, no_viz=True).ok
    with pytest.raises(ValueError, match=r"force=True") as err:
        swarm_fdir.run(short, out=out, in_process=True, no_viz=True)
    assert "--force" not in str(err.value)
    assert swarm_fdir.run(short, out=out, in_process=True, no_viz=True, force=True).ok


def test_flagging_an_agent_in_the_recording_warns_nothing(tmp_path) -> None:
    """An alarm draws a wireframe shell around the agent: the fill mode is one Rerun knows
    (a plain ``"wireframe"`` warned on every alarm and drew a solid blob)."""
    import rerun as rr

    from swarm_fdir.ground.viz import GroundRecorder

    rec = GroundRecorder(tmp_path / "g.rrd", "rid", "ground", 2)
    alarm = {"t_ns": 5 * 10**9, "kind": "alarm_raised", "agent": 1, "type": "pointing_actuator"}
    alarm |= {"metric": 2.0, "threshold": 1.0, "t_s": 5.0, "evidence_t_s": 4.0}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec.events([alarm])
    rec.close()
    assert rr.components.FillMode.MajorWireframe is not None


def test_the_readme_headline_is_what_the_default_run_prints() -> None:
    """The README's ``make demo`` headline: the stored reference run's ticks, H and messages
    (tests/data/reference, held to the digests), and the "first steps" section says two."""
    import gzip
    import json
    import re

    from tests.e2e_util import ROOT

    readme = (ROOT / "README.md").read_text()
    ref = json.loads(gzip.decompress((ROOT / "tests/data/reference/default.json.gz").read_bytes()))
    s = ref["summary"]
    line = re.search(r"(?m)^fdir: 11353 ticks.*$", readme).group(0)
    assert f"H {s['global']['H_final']:.4g};" in line
    assert f"messages {s['comms']['sent']} sent / {s['comms']['delivered']} delivered" in line
    assert "## Two commands" not in readme
    two = r"two commands do all the set-up[^#]*?```sh\nmake demo [^\n]*\nmake test [^\n]*\n```"
    assert re.search(two, readme)

"""``fdir rerun DIR KEY``: re-run one campaign row by its key, as a full ``fdir run``.

A campaign row (``runs.parquet`` column ``run_key``) is one resolved scenario: the grid point's
overrides, its seed and axis values applied to the base scenario. The campaign stores it beside
the row's result (``DIR/runs/KEY/scenario.toml``); a campaign written before that is loaded
again from its file (``DIR/campaign.json``: file and ``--seeds``) and the row found by key, its
digest checked against the stored result. The re-run writes every output of ``fdir run``
(summary, events, recording, windows table) and says whether its alarms are the row's (runs are
deterministic: they are, unless the code changed).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from swarm_fdir.app.options import RunOptions
from swarm_fdir.scenario import Scenario, ScenarioError, load_scenario
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.shell import BadInput


def row_scenario(campaign_dir: Path, key: str) -> tuple[Path, Scenario, dict]:
    """``(scenario file, scenario, stored result)`` of the row ``key`` of a campaign directory;
    :class:`BadInput` with one line naming what is missing."""
    row_dir = campaign_dir / "runs" / key
    result_file = row_dir / "result.json"
    if not result_file.is_file():
        known = sorted(p.name for p in (campaign_dir / "runs").glob("*") if p.is_dir())[:3]
        hint = f" (keys look like {', '.join(known)}: the run_key column)" if known else ""
        raise BadInput(f"{campaign_dir}: no campaign row {key!r}{hint}")
    stored = json.loads(result_file.read_text())
    toml_file = row_dir / "scenario.toml"
    if not toml_file.is_file():  # a campaign written before rows kept their scenario
        toml_file.write_text(_spec_from_campaign(campaign_dir, key, stored).toml)
    try:
        # relative paths in the row's scenario are the campaign base's (an absolute mesh path)
        return toml_file, load_scenario(toml_file), stored
    except ScenarioError as exc:
        raise BadInput(f"{toml_file}: {exc}") from None


def _spec_from_campaign(campaign_dir: Path, key: str, stored: dict):
    """The row's spec from the campaign file named in ``campaign.json``."""
    from swarm_fdir.studies.campaign import CampaignError, load_campaign

    manifest = json.loads((campaign_dir / "campaign.json").read_text())
    try:
        campaign = load_campaign(manifest["file"], seeds=manifest.get("seeds"))
    except CampaignError as exc:
        raise BadInput(f"{campaign_dir}: cannot load its campaign again: {exc}") from None
    spec = next((s for s in campaign.runs if s.key == key), None)
    if spec is None or spec.digest != stored.get("digest"):
        raise BadInput(
            f"{campaign_dir}: row {key} is no longer what {manifest['file']} makes (the file "
            "changed); re-run the campaign"
        )
    return spec


def rerun(
    campaign_dir: Path,
    key: str,
    *,
    out: Path | None = None,
    in_process: bool = False,
    force: bool = False,
    no_viz: bool = False,
) -> int:
    """Re-run the row, print where its outputs are and whether its alarms are the row's."""
    from swarm_fdir.app.launcher import execute

    path, scenario, stored = row_scenario(campaign_dir, key)
    out = out if out is not None else campaign_dir / "runs" / key / "replay"
    opts = RunOptions(
        scenario=path, out=out, in_process=in_process, force=force, no_viz=no_viz, quiet=True
    )
    result = execute(opts, scenario)
    summary = result.summary or {}
    mine = {str(a["id"]): a["alarms"] for a in summary.get("agents", []) if a.get("alarms")}
    theirs = {k: v for k, v in (stored.get("alarms") or {}).items() if v}
    same = _alarm_keys(mine) == _alarm_keys(theirs)
    print(
        f"fdir: campaign row {key} re-run in {out}: its alarms "
        + ("are the row's" if same else "DIFFER from the row's (the code changed?)"),
        file=sys.stderr,
    )
    return int(result.code) if same or result.code != ExitCode.OK else ExitCode.FAILED


def _alarm_keys(alarms: dict) -> dict[str, list[tuple]]:
    """What must agree between a row and its re-run: each agent's alarms' time and type."""
    return {
        agent: [(round(float(a["t_s"]), 6), a.get("type")) for a in rows]
        for agent, rows in alarms.items()
    }

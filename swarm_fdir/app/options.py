"""Typed options of the ``fdir`` commands, built from argparse in one place (:func:`from_args`).

Business logic takes these frozen dataclasses, never an ``argparse.Namespace``; the launcher
turns them back into its children's command lines with ``NodeOptions.to_argv``.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from swarm_fdir.wire import keys
from swarm_fdir.wire.shell import BusOptions, NodeOptions

_T = TypeVar("_T")

DEFAULT_LIVE_URL = "rerun+http://127.0.0.1:9876/proxy"


@dataclass(frozen=True, kw_only=True)
class RunOptions:
    """``fdir run SCENARIO --out DIR`` (and :func:`swarm_fdir.run`)."""

    scenario: Path
    out: Path
    seed: int | None = None
    quiet: bool = False
    in_process: bool = False
    no_viz: bool = False
    realtime_factor: float | None = None
    barrier_timeout_s: float = 30.0
    viewer: str | None = None  # stream live to this gRPC URL too
    serve_web: bool = False
    web_port: int = 9090
    grpc_port: int = 9877
    run_id: str | None = None
    router: str | None = None  # join this Zenoh router instead of a sim-hosted loopback peer
    secure: Path | None = None
    force: bool = False  # overwrite a previous run in ``out`` (never anything else)
    agents_per_process: int = 1  # agents hosted per agent process (consecutive ids)
    overrides: tuple[tuple[str, object], ...] = ()  # ``--set KEY=VALUE``: dotted file keys

    def node(
        self, run_id: str, endpoint: str, command: str, *, live_url: str | None
    ) -> NodeOptions:
        """The options of one child process of this run (``command``: sim, comms, ground, or
        the agents it hosts: ``agent-I``, ``agents-A-B``)."""
        if command.startswith("agents-"):
            agent_ids = keys.host_ids(command) or ()
        elif command.startswith("agent-"):
            agent_ids = (keys.agent_id(command),)
        else:
            agent_ids = ()
        listens = command == "sim" and not self.router and self.secure is None
        return NodeOptions(
            scenario=self.scenario.resolve(),
            run_id=run_id,
            out=self.out,
            seed=self.seed,
            no_viz=self.no_viz,
            viewer=None if self.no_viz else live_url,
            bus=BusOptions(
                listen=(endpoint,) if listens else (),
                connect=() if listens else (endpoint,),
                secure=self.secure,
            ),
            agent_ids=agent_ids,
            barrier_timeout_s=self.barrier_timeout_s,
            realtime_factor=self.realtime_factor,
            progress_every=50 if command == "sim" else 0,
        )


@dataclass(frozen=True, kw_only=True)
class CampaignOptions:
    """``fdir campaign CAMPAIGN --out DIR``."""

    campaign: Path
    out: Path
    workers: int = 1
    mode: str = "in-process"
    cluster: str | None = None
    seeds: int | None = None
    no_report: bool = False
    agents_per_process: int = 1
    no_shared_prefix: bool = False  # run every run from tick 0 (see run_campaign)
    keep_recordings: str | None = None  # "all" | "failures": recordings kept (run_campaign)


def bus_from_args(args: argparse.Namespace) -> BusOptions:
    """The ``--listen/--connect/--client/--secure`` flags."""
    return BusOptions(
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        client=bool(args.client),
        secure=args.secure,
    )


def node_from_args(args: argparse.Namespace) -> NodeOptions:
    """``fdir sim|agent|comms|ground`` flags."""
    return NodeOptions(
        scenario=args.scenario,
        run_id=args.run_id,
        out=args.out,
        seed=args.seed,
        overrides=tuple(args.set),
        recording_id=args.recording_id,
        no_viz=args.no_viz,
        viewer=args.viewer,
        bus=bus_from_args(args),
        agent_ids=getattr(args, "id", None) or (),
        barrier_timeout_s=getattr(args, "barrier_timeout", 30.0),
        realtime_factor=getattr(args, "realtime_factor", None),
        progress_every=getattr(args, "progress_every", 0),
        agent_hosts=tuple(getattr(args, "agent_host", None) or ()),
    )


def run_from_args(args: argparse.Namespace) -> RunOptions:
    """``fdir run`` flags."""
    return flags_to(
        RunOptions, args, barrier_timeout_s=args.barrier_timeout, overrides=tuple(args.set)
    )


def flags_to(cls: type[_T], args: argparse.Namespace, **renamed: object) -> _T:
    """The options dataclass ``cls`` from the flags of the same names (one rule for every
    command; ``renamed``: the fields whose flag is spelled or typed otherwise)."""
    assert dataclasses.is_dataclass(cls)
    named = {
        f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if f.name not in renamed
    }
    return cls(**named, **renamed)


def scenario_override(text: str) -> tuple[str, object]:
    """``--set KEY=VALUE`` (``fdir run`` and the node commands): a dotted scenario key in file
    units and its value, read as a TOML value (``1.0``, ``inf``, ``true``, ``[1, 2]``, ``"x"``), else as the bare string
    (``builtin:cube``). The scenario's own validation then checks key and value."""
    import tomllib

    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw or any(not part for part in key.split(".")):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give KEY=VALUE with a dotted scenario key, e.g. "
            "sensor.actuation_latency_s=1.0 or comms.drop_probability=0.3"
        )
    try:
        value: object = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def campaign_from_args(args: argparse.Namespace) -> CampaignOptions:
    """``fdir campaign`` flags."""
    return flags_to(CampaignOptions, args, keep_recordings=getattr(args, "keep_recordings", None))

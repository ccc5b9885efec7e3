"""The generalization suite: seeded random scenarios for FDIR quality (docs/fdir.md, "Generalization").

Case ``seed`` (an integer) draws everything from ``numpy.random.SeedSequence([SUITE_TAG, seed])``,
so a case is the same on every machine and independent of every other case:

* target: a procedural mesh, the union (concatenation) of 1-4 primitives -- boxes, cylinders,
  thin panels, spheres -- with an overall span of 1-25 m (log-uniform);
* agents: 2-12, on the default PROs (``inspection.orbits.default_pros``) scaled to the target, or
  on random drift-free PROs (radial amplitude, along-track offset, cross-track amplitude and
  phases drawn, redrawn until no two agents come within ``max(2 m, span/4)`` and none within
  ``span`` of the target's centre);
* camera: half-angle 5-20 deg, range 1.5x the farthest PRO point, ``k`` so that one second at the
  median range gives a quarter of the prior information (``k d^2 = 4 w``);
* time: ``dt_s`` in {0.5, 1, 2, 2.5, 5}, report interval in {30, 60, 90, 120} s, consensus every
  2-5 reports, ``duration_orbits`` (default 2);
* POIs 100-3000 (log-uniform), drop probability 0-0.5, Gilbert-Elliott bursts in half the cases,
  truth ``j2`` / ``two_body`` / ``hcw``, altitude 400-800 km, inclination 0-98 deg, comm radius
  unlimited or 0.8-1.2x the farthest agent range (at least ``MIN_RADIO_RANGE_M``);
* fault: ``"none"`` or one of the six types at 0.5-1.5x its nominal magnitude, on a random agent,
  starting at a random report tick in [20 %, 60 %] of the run; a spurious report lies in a
  random mode (``scaled`` or ``consistent``, docs/scenario.md).

:func:`case_document` gives the scenario as a TOML-ready dict (file units) plus the mesh as
vertices and faces; writing the mesh file is the caller's (:func:`write_mesh`). Pure apart from
:func:`write_mesh`: numpy, trimesh and the standard library.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import trimesh

from swarm_fdir.inspection.orbits import Pro, default_pros, mean_motion_rad_s, pro_state_lvlh
from swarm_fdir.scenario import LIAR_MODES, STUDIED_FAULT_TYPES
from swarm_fdir.scenario.faults import FAULT_BY_NAME

SUITE_TAG = 0x5017E
"""First word of every case's SeedSequence entropy (keeps the suite's streams apart)."""

DT_CHOICES_S = (0.5, 1.0, 2.0, 2.5, 5.0)
REPORT_CHOICES_S = (30.0, 60.0, 90.0, 120.0)
DYNAMICS = ("j2", "two_body", "hcw")
MIN_RADIO_RANGE_M = 50.0
"""A finite comm radius is at least this (a proximity radio reaches tens of metres at least)."""


@dataclass(frozen=True)
class SuiteCase:
    """One generated case.

    Attributes:
        seed: the case seed.
        fault: ``"none"`` or a fault type.
        doc: the scenario as a TOML-ready dict (file units), ``target.mesh`` left to the caller.
        vertices, faces: the procedural target mesh [m].
    """

    seed: int
    fault: str
    doc: dict[str, Any]
    vertices: np.ndarray
    faces: np.ndarray

    @property
    def cost(self) -> float:
        """A rough run cost, agent-ticks (the per-agent, per-tick work dominates), to pick slices."""
        t = self.doc["time"]
        seconds = (
            t["duration_orbits"]
            * 2
            * math.pi
            / mean_motion_rad_s(self.doc["orbit"]["altitude_km"] * 1e3)
        )
        return self.doc["agents"]["count"] * seconds / t["dt_s"]


def _primitive(rng: np.random.Generator, span_m: float) -> trimesh.Trimesh:
    """One random primitive of size ~``span_m``, randomly placed and rotated."""
    kind = rng.choice(["box", "cylinder", "panel", "sphere"])
    s = span_m * rng.uniform(0.3, 0.6)
    if kind == "box":
        mesh = trimesh.creation.box(extents=s * rng.uniform(0.4, 1.0, size=3))
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=0.25 * s, height=s * rng.uniform(0.5, 1.0))
    elif kind == "panel":
        mesh = trimesh.creation.box(extents=[s * 1.6, s * 0.5, max(0.01 * s, 0.005)])
    else:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.35 * s)
    angles = rng.uniform(0, 2 * math.pi, size=3)
    mesh.apply_transform(trimesh.transformations.euler_matrix(*angles))
    mesh.apply_translation(rng.uniform(-0.2, 0.2, size=3) * span_m)
    return mesh


def procedural_mesh(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A union of 1-4 primitives with an overall span of 1-25 m; returns (mesh, span [m])."""
    span = math.exp(rng.uniform(math.log(1.0), math.log(25.0)))
    parts = [_primitive(rng, span) for _ in range(int(rng.integers(1, 5)))]
    mesh = trimesh.Trimesh(
        vertices=np.concatenate([m.vertices for m in parts]),
        faces=np.concatenate(
            [
                m.faces + off
                for m, off in zip(
                    parts, np.cumsum([0] + [len(m.vertices) for m in parts[:-1]]), strict=True
                )
            ]
        ),
        process=False,
    )
    extent = float(np.max(mesh.extents))
    mesh.apply_scale(span / extent)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh, span


def _random_pros(rng: np.random.Generator, count: int, span_m: float, n: float) -> list[Pro]:
    """Random drift-free PROs around a target of ``span_m``, separated (see module doc)."""
    lo = max(2.0 * span_m, 5.0)
    hi = lo * rng.uniform(1.5, 4.0)
    ts = np.linspace(0, 2 * math.pi / n, 361)
    sep = max(2.0, span_m / 4)
    for _ in range(200):
        pros = [
            Pro(
                rho_x_m=float(rng.uniform(lo, hi) / 2.2),
                rho_y_m=float(rng.uniform(-0.3, 0.3) * lo),
                rho_z_m=float(rng.uniform(0.2, 1.5) * lo),
                alpha_rad=float(rng.uniform(0, 2 * math.pi)),
                beta_rad=float(rng.uniform(0, 2 * math.pi)),
            )
            for _ in range(count)
        ]
        pos = np.stack([pro_state_lvlh(p, n, ts)[:, :3] for p in pros])
        if np.linalg.norm(pos, axis=-1).min() < span_m:
            continue
        if all(
            np.linalg.norm(pos[i] - pos[j], axis=-1).min() > sep
            for i in range(count)
            for j in range(i)
        ):
            return pros
    scale = lo / 30.0
    return _scaled_default(count, scale)


def _scaled_default(count: int, scale: float) -> list[Pro]:
    """The default PROs (30-60 m) scaled by ``scale``."""
    return [
        Pro(
            rho_x_m=p.rho_x_m * scale,
            rho_y_m=p.rho_y_m * scale,
            rho_z_m=p.rho_z_m * scale,
            alpha_rad=p.alpha_rad,
            beta_rad=p.beta_rad,
        )
        for p in default_pros(count)
    ]


def case(seed: int, fault: str | None = None, *, duration_orbits: float = 2.0) -> SuiteCase:
    """Generate case ``seed``; ``fault`` forces the fault type (``None``: drawn, "none" included)."""
    rng = np.random.default_rng(np.random.SeedSequence([SUITE_TAG, seed]))
    mesh, span = procedural_mesh(rng)
    altitude_km = float(rng.uniform(400.0, 800.0))
    n = mean_motion_rad_s(altitude_km * 1e3)
    count = int(rng.integers(2, 13))
    if rng.uniform() < 0.3:
        pros = _scaled_default(count, max(2.0 * span, 5.0) / 30.0)
    else:
        pros = _random_pros(rng, count, span, n)
    ts = np.linspace(0, 2 * math.pi / n, 361)
    ranges = np.stack([np.linalg.norm(pro_state_lvlh(p, n, ts)[:, :3], axis=-1) for p in pros])
    far = float(ranges.max())
    d_med = float(np.median(ranges))
    dt = float(rng.choice(DT_CHOICES_S))
    report = float(rng.choice(REPORT_CHOICES_S))
    bursts = rng.uniform() < 0.5
    fault_type = fault if fault is not None else str(rng.choice(("none", *STUDIED_FAULT_TYPES)))
    period_s = 2 * math.pi / n
    duration_s = duration_orbits * period_s
    doc: dict[str, Any] = {
        "name": f"suite-{seed}",
        "seed": int(rng.integers(0, 2**62)),
        "orbit": {
            "altitude_km": altitude_km,
            "inclination_deg": float(rng.uniform(0.0, 98.0)),
            "dynamics": str(rng.choice(DYNAMICS)),
        },
        "target": {"n_pois": int(math.exp(rng.uniform(math.log(100), math.log(3000))))},
        "sensor": {
            "fov_half_angle_deg": float(rng.uniform(5.0, 20.0)),
            "max_range_m": 1.5 * far,
            "max_incidence_deg": float(rng.uniform(60.0, 85.0)),
            "variance_coeff": 4.0 / d_med**2,
        },
        "time": {"dt_s": dt, "duration_orbits": duration_orbits},
        "comms": {
            "radius_m": math.inf
            if rng.uniform() < 0.5
            else max(far * float(rng.uniform(0.8, 1.2)), MIN_RADIO_RANGE_M),
            "drop_probability": float(rng.uniform(0.0, 0.5)),
            "burst_p_enter": float(rng.uniform(0.001, 0.01)) if bursts else 0.0,
            "burst_p_exit": float(rng.uniform(0.1, 0.5)) if bursts else 1.0,
        },
        "fdir": {
            "report_interval_s": report,
            "consensus_interval_s": report * int(rng.integers(2, 6)),
        },
        "agents": {
            "count": count,
            "pro": [
                {
                    "rho_x_m": p.rho_x_m,
                    "rho_y_m": p.rho_y_m,
                    "rho_z_m": p.rho_z_m,
                    "alpha_deg": math.degrees(p.alpha_rad) % 360.0,
                    "beta_deg": math.degrees(p.beta_rad) % 360.0,
                }
                for p in pros
            ],
        },
    }
    if fault_type != "none":
        scale = float(rng.uniform(0.5, 1.5))
        spec = FAULT_BY_NAME[fault_type]
        magnitude = spec.from_si(spec.nominal_si * scale)  # the file's unit
        reports = int(duration_s // report)
        start = report * int(rng.integers(max(1, int(0.2 * reports)), max(2, int(0.6 * reports))))
        doc["faults"] = [
            {
                "agent": int(rng.integers(0, count)),
                "type": fault_type,
                "start_s": start,
                "magnitude": magnitude,
            }
        ]
        if fault_type == "spurious_report":  # drawn last: every other draw is unchanged
            doc["faults"][0]["mode"] = str(rng.choice(LIAR_MODES))
    return SuiteCase(
        seed=seed,
        fault=fault_type,
        doc=doc,
        vertices=np.asarray(mesh.vertices),
        faces=np.asarray(mesh.faces),
    )


VARIANTS: Final[tuple[str, ...]] = (
    "orbit_actuator:bias",
    "pointing_actuator:stuck",
    "spurious_report:counts",
    "spurious_report:collude",
)
"""Issue 36's fault classes as suite variants (:func:`with_variant`): ``type:mode``, or
``spurious_report:collude`` (two consistent liars confirming each other). Any of them, and any
plain type, may end in ``@R`` for an incipient fault ramping over ``R`` seconds, and then in
``~D`` for an intermittent one that stops after ``D`` seconds (``nav_sensor~1200``)."""


def with_variant(doc: dict[str, Any], variant: str) -> dict[str, Any]:
    """``doc`` (a suite case's, with its one fault) turned into ``variant`` (:data:`VARIANTS`).

    The draws of the case are kept (agent, start, the size scale): the mode's nominal magnitude
    times the case's scale; a colluder is the next agent id, with the same lie.
    """
    out = copy.deepcopy(doc)
    variant, _, lasts = variant.partition("~")
    name, _, ramp = variant.partition("@")
    fault_type, _, mode = name.partition(":")
    (fault,) = out["faults"]
    spec = FAULT_BY_NAME[fault_type]
    scale = spec.to_si(float(fault["magnitude"])) / spec.nominal_si if spec.nominal_si else 1.0
    if mode == "collude":
        fault["mode"] = "consistent"
        partner = (int(fault["agent"]) + 1) % int(out["agents"]["count"])
        fault["colluding_with"] = partner
        out["faults"].append({**fault, "agent": partner, "colluding_with": int(fault["agent"])})
    elif mode:
        m = spec.mode(mode)
        fault["mode"] = mode
        fault["magnitude"] = spec.from_si(m.nominal_si * scale)  # as the case sizes the type
    if ramp:
        for f in out["faults"]:
            f["ramp_s"] = float(ramp)
    if lasts:  # an intermittent fault: it stops after ``lasts`` seconds
        for f in out["faults"]:
            f["duration_s"] = float(lasts)
    return out


def write_mesh(c: SuiteCase, directory: Path) -> Path:
    """Write the case's mesh as PLY under ``directory`` (named by content; idempotent)."""
    mesh = trimesh.Trimesh(vertices=c.vertices, faces=c.faces, process=False)
    exported = mesh.export(file_type="ply")
    data = exported if isinstance(exported, bytes) else str(exported).encode()
    digest = hashlib.sha256(data).hexdigest()[:16]
    path = Path(directory) / f"suite-mesh-{digest}.ply"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    return path


MESH_DIR = Path(tempfile.gettempdir()) / "swarm-fdir-suite"
"""Where the suite's meshes are written by default (content-named, shared by every user)."""


def seeds_within(
    first_seed: int,
    count: int,
    max_cost: float,
    *,
    duration_orbits: float,
    probe: str | None = "none",
) -> list[int]:
    """The first ``count`` case seeds from ``first_seed`` whose ``cost`` is at most ``max_cost``.

    The cost is the ``probe`` fault's case (a case's cost does not depend on its fault). Raises
    ``ValueError`` naming ``max_cost`` when fewer than ``count`` are found in ``100 count`` seeds.
    """
    seeds: list[int] = []
    seed = first_seed
    while len(seeds) < count:
        if seed - first_seed > 100 * count:
            raise ValueError(f"max_cost = {max_cost!r}: too few suite cases are that cheap")
        if case(seed, probe, duration_orbits=duration_orbits).cost <= max_cost:
            seeds.append(seed)
        seed += 1
    return seeds


def scenario_doc(c: SuiteCase, mesh_dir: Path = MESH_DIR) -> dict[str, Any]:
    """The case's scenario as a TOML-ready dict with its mesh written under ``mesh_dir``."""
    doc = dict(c.doc)
    doc["target"] = {**doc["target"], "mesh": str(write_mesh(c, mesh_dir))}
    return doc

"""The BSK-RL peer's offline stand-in support data (``bench/peer_support_data.py``).

Basilisk itself is not installed in the project's venv, so these check the files' content
against what Basilisk's readers require and against known astronomy, not by loading them.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def psd():
    spec = importlib.util.spec_from_file_location(
        "peer_support_data", ROOT / "bench" / "peer_support_data.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gravity_file_has_the_jpl_header_and_every_row_to_degree_10(psd):
    rows = [line.split(",") for line in psd.gravity_text().splitlines()]
    header = rows[0]
    # Basilisk's loadGravFromFileToList: radius, mu, sigma_mu, max degree, max order,
    # normalised flag (must be 1), reference longitude and latitude (must be 0)
    assert float(header[0]) == pytest.approx(6378136.3)
    assert float(header[1]) == pytest.approx(3.986004415e14)
    assert (int(header[3]), int(header[4]), int(header[5])) == (10, 10, 1)
    assert float(header[6]) == 0.0 and float(header[7]) == 0.0
    body = [(int(r[0]), int(r[1]), float(r[2]), float(r[3])) for r in rows[1:]]
    assert [(n, m) for n, m, _, _ in body] == [(n, m) for n in range(11) for m in range(n + 1)]
    c20 = next(c for n, m, c, _ in body if (n, m) == (2, 0))
    # J2 = -sqrt(5) C20_bar = 1.08263e-3
    assert -math.sqrt(5.0) * c20 == pytest.approx(1.08263e-3, rel=1e-4)


def test_leap_seconds_end_at_37_s_in_2017(psd):
    text = psd.lsk_text()
    assert text.startswith("KPL/LSK")
    assert "37,   @2017-JAN-1 )" in text
    assert text.count("@") == 28


def test_sun_direction_at_the_peer_epoch_is_the_june_sun(psd):
    # 2021-06-15 12:00 TDB: 7836 days after J2000; the Sun's ecliptic longitude is 84.3 deg
    et = 7836 * 86400.0
    x, y, z = psd.emb_state_j2000(et)[:3]
    sun = [-x, -y, -z]  # the Sun seen from the Earth, equatorial J2000
    eps = math.radians(psd.OBLIQUITY_J2000_DEG)
    ecl_y = math.cos(eps) * sun[1] + math.sin(eps) * sun[2]
    ecl_z = -math.sin(eps) * sun[1] + math.cos(eps) * sun[2]
    lon = math.degrees(math.atan2(ecl_y, sun[0])) % 360.0
    assert lon == pytest.approx(84.3, abs=1.5)
    assert abs(ecl_z) < 1e-6 * psd.AU_KM  # in the ecliptic
    assert math.hypot(*sun) == pytest.approx(psd.AU_KM)


def test_circular_orbit_speed_matches_the_sun_gm(psd):
    vx, vy, vz = psd.emb_state_j2000(1.0e8)[3:]
    v = math.sqrt(vx * vx + vy * vy + vz * vz)
    assert v == pytest.approx(29.78, abs=0.01)  # km/s

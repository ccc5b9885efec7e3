"""Offline stand-in for the Basilisk support data that BSK-RL's RSO-inspection environment loads.

Basilisk (``bsk``) fetches its support data from GitHub and NAIF on first use. This machine
reaches no host but the package registries, so ``bench/bench_peer_bskrl.py --peer-env DIR``
writes these stand-ins instead, with the peer's own interpreter (the SPK file is written through
Basilisk's bundled CSPICE, ``Basilisk.topLevelModules.pyswice``)::

    <venv>/lib/supportData/LocalGravData/GGM03S.txt        Earth gravity field, degree/order 10
    <venv>/lib/supportData/EphemerisData/de430.bsp         Sun, Earth-Moon barycentre, Earth
    <venv>/lib/supportData/EphemerisData/naif0012.tls      leap seconds (complete through 2017)
    <venv>/lib/supportData/EphemerisData/pck00010.tpc      Earth and Sun size and orientation
    <venv>/lib/supportData/EphemerisData/de-403-masses.tpc GM of Sun, Earth, Moon, EMB

Basilisk looks for a ``supportData/`` folder up to six levels above
``Basilisk/utilities/supportDataTools/``; ``<venv>/lib/supportData`` is one of them.

What differs from the real files, and why it does not change the timing
------------------------------------------------------------------------
* **Gravity**: the header (R = 6378.1363 km, mu = 398600.4415 km^3/s^2, normalised, degree and
  order 10) and every row up to degree 10 are present, as in GGM03S; the coefficients up to
  degree 4 are the published EGM2008 values (close to GGM03S at these degrees), higher ones are
  zero. Basilisk evaluates the full degree-10 recursion whatever the values, so the cost per
  step is the real one.
* **Ephemeris**: the Earth-Moon barycentre moves on a two-body (SPK type 5) circular orbit of
  1 AU about the Sun, phased so that the Sun's ecliptic longitude at the run's epoch
  (2021-06-15) is the real one within about 1 deg; the Sun sits at the solar-system barycentre
  and the Earth at the Earth-Moon barycentre (type 8, zero offsets). Sun direction, eclipses
  and illumination are therefore about 1 deg off the real ones; SPICE evaluates the same kind of
  segments per call.
* **Leap seconds** are the real table (TAI - UTC = 37 s since 2017-01-01).
* **PCK**: the IAU 2009 Earth and Sun radii, pole and prime meridian (what the spice interface
  reads); the real file also holds every other body.

Usage: ``PEER_PYTHON bench/peer_support_data.py SUPPORT_DIR`` (writes the files, prints them).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

AU_KM = 149_597_870.7
GM_SUN_KM3_S2 = 1.3271244004193938e11
GM_EARTH_KM3_S2 = 3.9860043550702266e05
GM_MOON_KM3_S2 = 4.9028000661637961e03
OBLIQUITY_J2000_DEG = 23.439291
# Earth's heliocentric ecliptic longitude at the J2000 epoch (100.46 deg + 180 deg for the Sun's
# mean longitude 280.46 deg) and its mean rate: good to ~1 deg over decades.
EARTH_LONGITUDE_J2000_DEG = 100.46
MEAN_MOTION_DEG_PER_DAY = 0.9856474
COVER_FROM_ET_S = 0.0  # 2000-01-01 12:00 TDB
COVER_TO_ET_S = 1.6e9  # ~2050

LEAP_SECONDS = (
    (10, "1972-JAN-1"),
    (11, "1972-JUL-1"),
    (12, "1973-JAN-1"),
    (13, "1974-JAN-1"),
    (14, "1975-JAN-1"),
    (15, "1976-JAN-1"),
    (16, "1977-JAN-1"),
    (17, "1978-JAN-1"),
    (18, "1979-JAN-1"),
    (19, "1980-JAN-1"),
    (20, "1981-JUL-1"),
    (21, "1982-JUL-1"),
    (22, "1983-JUL-1"),
    (23, "1985-JUL-1"),
    (24, "1988-JAN-1"),
    (25, "1990-JAN-1"),
    (26, "1991-JAN-1"),
    (27, "1992-JUL-1"),
    (28, "1993-JUL-1"),
    (29, "1994-JUL-1"),
    (30, "1996-JAN-1"),
    (31, "1997-JUL-1"),
    (32, "1999-JAN-1"),
    (33, "2006-JAN-1"),
    (34, "2009-JAN-1"),
    (35, "2012-JUL-1"),
    (36, "2015-JUL-1"),
    (37, "2017-JAN-1"),
)

# Normalised EGM2008 coefficients (degree, order, C, S) up to degree 4.
GRAVITY_LOW_DEGREE = {
    (2, 0): (-4.84165143790815e-04, 0.0),
    (2, 1): (-2.06615509074176e-10, 1.38441389137979e-09),
    (2, 2): (2.43938357328313e-06, -1.40027370385934e-06),
    (3, 0): (9.57161207093473e-07, 0.0),
    (3, 1): (2.03046201047864e-06, 2.48200415856872e-07),
    (3, 2): (9.04787894809528e-07, -6.19005475177618e-07),
    (3, 3): (7.21321757121568e-07, 1.41434926192941e-06),
    (4, 0): (5.39965866638991e-07, 0.0),
    (4, 1): (-5.36157389388867e-07, -4.73567346518086e-07),
    (4, 2): (3.50501623962649e-07, 6.62480026275829e-07),
    (4, 3): (9.90856766672321e-07, -2.00956723567452e-07),
    (4, 4): (-1.88519633023033e-07, 3.08803882149194e-07),
}
GRAVITY_DEGREE = 10


def gravity_text() -> str:
    """GGM03S-format CSV: a JPL header row, then ``n, m, C, S, sigma_C, sigma_S`` rows."""
    rows = ["6378.136300e3,3.986004415e14,0.0,10,10,1,0.0,0.0"]
    for n in range(GRAVITY_DEGREE + 1):
        for m in range(n + 1):
            c, s = GRAVITY_LOW_DEGREE.get((n, m), (1.0 if (n, m) == (0, 0) else 0.0, 0.0))
            rows.append(f"{n},{m},{c:.14e},{s:.14e},0.0,0.0")
    return "\n".join(rows) + "\n"


def lsk_text() -> str:
    """A NAIF leap-seconds kernel with the real table."""
    table = "\n".join(
        f"{'DELTET/DELTA_AT        = ( ' if i == 0 else ' ' * 27}{n},   @{d}"
        + (" )" if i == len(LEAP_SECONDS) - 1 else "")
        for i, (n, d) in enumerate(LEAP_SECONDS)
    )
    return (
        "KPL/LSK\n\nStand-in written by swarm-fdir bench/peer_support_data.py.\n\n\\begindata\n\n"
        "DELTET/DELTA_T_A       =   32.184\nDELTET/K               =    1.657D-3\n"
        "DELTET/EB              =    1.671D-2\n"
        "DELTET/M               = (  6.239996D0   1.99096871D-7 )\n\n"
        f"{table}\n\n\\begintext\n"
    )


def pck_text() -> str:
    """IAU 2009 size and orientation of the Earth and the Sun (text PCK)."""
    return (
        "KPL/PCK\n\nStand-in written by swarm-fdir bench/peer_support_data.py.\n\n\\begindata\n\n"
        "BODY399_RADII     = ( 6378.1366   6378.1366   6356.7519 )\n"
        "BODY399_POLE_RA   = (    0.      -0.641         0. )\n"
        "BODY399_POLE_DEC  = (   90.      -0.557         0. )\n"
        "BODY399_PM        = (  190.147  360.9856235     0. )\n"
        "BODY10_RADII      = ( 696000.  696000.  696000. )\n"
        "BODY10_POLE_RA    = (  286.13       0.          0. )\n"
        "BODY10_POLE_DEC   = (   63.87       0.          0. )\n"
        "BODY10_PM         = (   84.176     14.18440     0. )\n\n\\begintext\n"
    )


def masses_text() -> str:
    """GM values (km^3/s^2) of the bodies the ephemeris holds (DE403 masses kernel format)."""
    gm_emb = GM_EARTH_KM3_S2 + GM_MOON_KM3_S2
    return (
        "KPL/PCK\n\nStand-in written by swarm-fdir bench/peer_support_data.py.\n\n\\begindata\n\n"
        f"BODY10_GM  = ( {GM_SUN_KM3_S2:.16E} )\nBODY3_GM   = ( {gm_emb:.16E} )\n"
        f"BODY399_GM = ( {GM_EARTH_KM3_S2:.16E} )\nBODY301_GM = ( {GM_MOON_KM3_S2:.16E} )\n\n"
        "\\begintext\n"
    )


def emb_state_j2000(et_s: float) -> list[float]:
    """Earth-Moon barycentre wrt the Sun, J2000 equatorial (km, km/s): a circular 1 AU orbit."""
    days = et_s / 86400.0
    lon = math.radians(EARTH_LONGITUDE_J2000_DEG + MEAN_MOTION_DEG_PER_DAY * days)
    v = math.sqrt(GM_SUN_KM3_S2 / AU_KM)
    x, y = AU_KM * math.cos(lon), AU_KM * math.sin(lon)  # ecliptic
    vx, vy = -v * math.sin(lon), v * math.cos(lon)
    eps = math.radians(OBLIQUITY_J2000_DEG)
    c, s = math.cos(eps), math.sin(eps)
    return [x, c * y, s * y, vx, c * vy, s * vy]


def write_spk(path: Path) -> None:
    """The stand-in ``de430.bsp``: EMB about the Sun (type 5), Sun at the SSB, Earth at the EMB."""
    from Basilisk.topLevelModules import pyswice as sp

    path.unlink(missing_ok=True)
    handle_out = sp.new_spiceIntArray(1)
    sp.spkopn_c(str(path), "swarm-fdir stand-in", 0, handle_out)
    handle = sp.spiceIntArray_getitem(handle_out, 0)

    def doubles(values: list[float]):
        arr = sp.new_doubleArray(len(values))
        for i, v in enumerate(values):
            sp.doubleArray_setitem(arr, i, float(v))
        return arr

    epochs = [COVER_FROM_ET_S, COVER_TO_ET_S]
    states = [x for et in epochs for x in emb_state_j2000(et)]
    sp.spkw05_c(
        handle, 3, 10, "J2000", COVER_FROM_ET_S, COVER_TO_ET_S, "EMB about the Sun",
        GM_SUN_KM3_S2, len(epochs), doubles(states), doubles(epochs),
    )  # fmt: skip
    zeros = doubles([0.0] * 12)
    step = COVER_TO_ET_S - COVER_FROM_ET_S
    for body, center, name in ((10, 0, "Sun at the SSB"), (3, 0, "SSB"), (399, 3, "Earth at EMB")):
        if (body, center) == (3, 0):
            continue  # the EMB is given about the Sun, which sits at the SSB
        sp.spkw08_c(
            handle, body, center, "J2000", COVER_FROM_ET_S, COVER_TO_ET_S, name,
            1, 2, zeros, COVER_FROM_ET_S, step,
        )  # fmt: skip
    sp.spkcls_c(handle)


def write_support_data(root: Path) -> list[Path]:
    """Write every stand-in file under ``root`` (a ``supportData`` folder); return their paths."""
    grav = root / "LocalGravData" / "GGM03S.txt"
    ephem = root / "EphemerisData"
    texts = {
        grav: gravity_text(),
        ephem / "naif0012.tls": lsk_text(),
        ephem / "pck00010.tpc": pck_text(),
        ephem / "de-403-masses.tpc": masses_text(),
    }
    for path, text in texts.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    write_spk(ephem / "de430.bsp")
    return [*texts, ephem / "de430.bsp"]


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: PEER_PYTHON bench/peer_support_data.py SUPPORT_DIR")
    for p in write_support_data(Path(sys.argv[1])):
        print(f"wrote {p} ({p.stat().st_size} bytes)")

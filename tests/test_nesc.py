"""NASA NESC 6-DOF check cases 1, 2, 6 and 9 (NASA/TM-2015-218675) against the sim_04 reference.

One simulation per case (cached for the module); one assertion per (case, compared NESC column): the
worst difference over the whole-second samples 0..30 s must be within the foundation issue's tolerance
(:data:`flightsim_jax.verification.nesc.TOLERANCES`: altitude 0.05 ft, Earth-relative velocity 1e-3
ft/s, latitude/longitude 1e-8 deg, body rates 1e-4 deg/s, Euler angles 1e-3 deg, air data 1e-5 relative,
Mach and dynamic pressure 1e-5 relative or 1e-6 absolute near zero). The two case 9 rows the reference
and the 1976 standard cannot both meet (``nesc.KNOWN_DEVIATIONS``) are held to their documented bounds
instead, and the longitude one is explained by a run with sim_04's own density.
"""

import csv
import functools
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax._math.interp import Table1D
from flightsim_jax.environment import US1976Atmosphere
from flightsim_jax.environment._base import AbstractAtmosphere, AtmosphereOut
from flightsim_jax.verification import nesc

# The issue's tolerances, written out here so that a change to the library's table cannot loosen the test.
ISSUE_TOLERANCES = {
    "altitudeMsl_ft": 0.05,
    "feVelocity_ft_s_X": 1e-3,
    "feVelocity_ft_s_Y": 1e-3,
    "feVelocity_ft_s_Z": 1e-3,
    "latitude_deg": 1e-8,
    "longitude_deg": 1e-8,
    "bodyAngularRateWrtEi_deg_s_Roll": 1e-4,
    "bodyAngularRateWrtEi_deg_s_Pitch": 1e-4,
    "bodyAngularRateWrtEi_deg_s_Yaw": 1e-4,
    "eulerAngle_deg_Roll": 1e-3,
    "eulerAngle_deg_Pitch": 1e-3,
    "eulerAngle_deg_Yaw": 1e-3,
    "airDensity_slug_ft3": 1e-5,
    "ambientPressure_lbf_ft2": 1e-5,
    "ambientTemperature_dgR": 1e-5,
    "speedOfSound_ft_s": 1e-5,
    "mach": 1e-5,
    "dynamicPressure_lbf_ft2": 1e-5,
}

# What each case must compare (the issue: kinematics everywhere, rotation for 2, air data for 6 and 9).
KINEMATIC = ["altitudeMsl_ft", "feVelocity_ft_s_X", "feVelocity_ft_s_Y", "feVelocity_ft_s_Z", "latitude_deg",
             "longitude_deg"]
ROTATION = [f"bodyAngularRateWrtEi_deg_s_{a}" for a in ("Roll", "Pitch", "Yaw")] + [
    f"eulerAngle_deg_{a}" for a in ("Roll", "Pitch", "Yaw")]
AIR = ["airDensity_slug_ft3", "ambientPressure_lbf_ft2", "ambientTemperature_dgR", "speedOfSound_ft_s", "mach",
       "dynamicPressure_lbf_ft2"]
EXPECTED_COLUMNS = {1: KINEMATIC, 2: KINEMATIC + ROTATION, 6: KINEMATIC + AIR, 9: KINEMATIC + AIR}

PAIRS = [(case, col) for case, cols in EXPECTED_COLUMNS.items() for col in cols]
WITHIN = [(case, col) for case, col in PAIRS if (case, col) not in nesc.KNOWN_DEVIATIONS]

# The documented bounds of the two case 9 rows that sim_04 and the 1976 standard cannot both meet (the
# reasons: nesc.KNOWN_DEVIATIONS). Measured 1.030e-5 relative and 1.261e-8 deg. These are asserted, not
# expected to fail: an expected failure would pass however large the error grew.
DEVIATION_BOUNDS = {
    (9, "ambientPressure_lbf_ft2"): 1.1e-5,  # relative
    (9, "longitude_deg"): 1.4e-8,  # [deg]
}


@functools.cache
def _rows(case):
    """One run per case for the whole module: quantity -> comparison row."""
    return {row["quantity"]: row for row in nesc.compare_case(case)}


@pytest.mark.parametrize("case", sorted(EXPECTED_COLUMNS))
def test_case_compares_every_required_column(case):
    assert sorted(_rows(case)) == sorted(EXPECTED_COLUMNS[case])


@pytest.mark.parametrize("case,quantity", WITHIN, ids=[f"case{c}-{q}" for c, q in WITHIN])
def test_within_issue_tolerance(case, quantity):
    row = _rows(case)[quantity]
    assert np.isfinite(row["worst"])
    assert row["tolerance"] <= ISSUE_TOLERANCES[quantity]  # the library's table is not looser than the issue
    assert row["worst"] <= ISSUE_TOLERANCES[quantity], (
        f"case {case} {quantity}: worst difference {row['worst']:.3e} > tolerance {ISSUE_TOLERANCES[quantity]:.1e}"
    )


def test_comparison_detects_a_wrong_trajectory():
    """The comparison is sensitive: the same case run with the drag coefficient doubled must fail."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from flightsim_jax import simulate

    models, y0 = nesc.CASES[6][1]()
    models = eqx.tree_at(lambda m: m.aerodynamics.cd, models, jnp.asarray(0.2))
    ref = nesc.reference(6)
    sol = simulate(models, y0, 30.0, ts=jnp.asarray(ref["time"]), outputs=nesc.OUTPUTS)
    sim = nesc.to_nesc(jax.device_get(sol.outputs))
    assert nesc.worst_difference("altitudeMsl_ft", sim["altitudeMsl_ft"], ref["altitudeMsl_ft"]) > 1.0


def test_known_deviation_is_in_the_reference_itself():
    """The reason given for case 9's pressure: sim_04's pressure, density and temperature are not related
    by the 1976 standard's gas constant R*/M0 (they imply 287.0558 J/(kg K)), and its sea-level pressure is
    not the standard's defined 101325 Pa."""
    ref = nesc.reference(9)
    p = ref["ambientPressure_lbf_ft2"] * nesc.LBF / nesc.FT**2
    rho = ref["airDensity_slug_ft3"] * nesc.SLUG / nesc.FT**3
    t = ref["ambientTemperature_dgR"] * nesc.RANKINE
    r_ref = p / (rho * t)
    r_standard = 8.31432e3 / 28.9644
    assert np.all(np.abs(r_ref / r_standard - 1) > 9e-6)
    assert abs(p[0] / 101325.0 - 1) > 1e-5


@pytest.mark.parametrize("case,quantity", sorted(DEVIATION_BOUNDS), ids=[f"case{c}-{q}" for c, q in sorted(DEVIATION_BOUNDS)])
def test_known_deviation_within_documented_bound(case, quantity):
    """The two rows over the issue's tolerance stay within their documented bound, and the comparison
    table still marks them as known deviations (with their note), not as failures."""
    assert set(DEVIATION_BOUNDS) == set(nesc.KNOWN_DEVIATIONS)
    row = _rows(case)[quantity]
    assert np.isfinite(row["worst"])
    assert row["worst"] <= DEVIATION_BOUNDS[(case, quantity)], (
        f"case {case} {quantity}: worst difference {row['worst']:.3e} > documented bound "
        f"{DEVIATION_BOUNDS[(case, quantity)]:.1e}")
    assert row["known_deviation"] and not row["ok"]
    table = nesc.format_table([row])
    assert "over (known, see note)" in table and nesc.KNOWN_DEVIATIONS[(case, quantity)] in table


class _DensityScaledUS1976(AbstractAtmosphere):
    """US 1976 with its density multiplied by a tabulated factor of geodetic altitude [m] (linear
    interpolation): here sim_04's own density over the 1976 standard's, along the case 9 reference."""

    factor: Table1D

    def __call__(self, altitude):
        out = US1976Atmosphere()(altitude)
        return AtmosphereOut(out.density * self.factor(altitude), out.pressure, out.temperature,
                             out.speed_of_sound)


def _sim04_density_factor():
    """sim_04's density / the 1976 standard's, against altitude [m], from every 0.1 s row of the case 9
    reference up to the apex (3.26 km at 24.1 s, the climbing branch); the descending rows must give the same factor
    at their altitudes (sim_04's density is a function of altitude alone)."""
    text = resources.files(nesc.__name__.rsplit(".", 1)[0]).joinpath("data/Atmos_09_sim_04.csv").read_text()
    rows = [r for r in csv.DictReader(text.splitlines()) if float(r["time"]) <= 30.0 + 1e-9]
    h = np.array([float(r["altitudeMsl_ft"]) for r in rows]) * nesc.FT
    rho = np.array([float(r["airDensity_slug_ft3"]) for r in rows]) * nesc.SLUG / nesc.FT**3
    rho_std = np.asarray(jax.vmap(lambda z: US1976Atmosphere()(z).density)(jnp.asarray(h)))
    factor = rho / rho_std
    apex = int(np.argmax(h))
    assert np.all(np.diff(h[: apex + 1]) > 0)
    descending = np.interp(h[apex + 1:], h[: apex + 1], factor[: apex + 1])
    assert np.max(np.abs(descending - factor[apex + 1:])) < 2e-11  # measured 5.3e-12
    return h[: apex + 1], factor[: apex + 1]


def test_case9_longitude_with_sim04_density():
    """Why the case 9 longitude row is over 1e-8 deg: with sim_04's own density substituted for the 1976
    standard's (a density-scaled US 1976, scale factor interpolated from the reference's density column;
    the factor is up to 1 + 8.6e-7), the longitude difference falls below 5e-9 deg. The factor moves the
    longitude, so the residual is the density's doing, not the kinematics'."""
    import equinox as eqx

    from flightsim_jax import simulate

    h, factor = _sim04_density_factor()
    assert 5e-7 < np.max(np.abs(factor - 1.0)) < 1e-5  # sim_04's density really differs, within its tolerance
    models, y0 = nesc.CASES[9][1]()
    models = eqx.tree_at(lambda m: m.atmosphere, models, _DensityScaledUS1976(Table1D(h, factor)))
    ref = nesc.reference(9)
    sol = simulate(models, y0, 30.0, ts=jnp.asarray(ref["time"]), outputs=nesc.OUTPUTS)
    sim = nesc.to_nesc(jax.device_get(sol.outputs))
    worst = nesc.worst_difference("longitude_deg", sim["longitude_deg"], ref["longitude_deg"])
    print(f"case 9 longitude with sim_04 density: {worst:.3e} deg (US 1976: {_rows(9)['longitude_deg']['worst']:.3e})")
    assert worst < 5e-9  # measured 3.03e-9 deg (1.261e-8 with the 1976 standard's density)
    # the substitution took: sim_04's density along the run, to 2.6e-8 relative (8.6e-7 with US 1976)
    assert nesc.worst_difference("airDensity_slug_ft3", sim["airDensity_slug_ft3"], ref["airDensity_slug_ft3"]) < 8e-8

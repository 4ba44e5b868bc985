"""Tests of the U.S. Standard Atmosphere 1976 kernel against the standard's printed tables.

Reference values are copied from *U.S. Standard Atmosphere, 1976*, NOAA-S/T 76-1562: temperature,
pressure and density at the layer-base geopotential heights of Table 4 (five figures, which the tables
truncate in some columns and round in others, so P and rho are checked to one unit of the last printed
digit), and Table I (geometric altitude) from -5 km and above 86 km.
"""

import importlib.util
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flightsim_jax.environment import _us1976  # noqa: E402
from flightsim_jax.environment._us1976 import us1976_properties  # noqa: E402

R0 = 6356766.0  # [m]
properties = jax.jit(us1976_properties)
density = jax.jit(lambda z: us1976_properties(z)[2])
density_gradient = jax.jit(jax.grad(lambda z: us1976_properties(z)[2]))


def geometric(h):
    """Geometric altitude [m] of geopotential height ``h`` [m']."""
    return R0 * h / (R0 - h)


def last_digit_unit(printed):
    """One unit of the last printed digit of a number written as in the tables (e.g. '2.2632E+04')."""
    mantissa, _, exponent = printed.upper().partition("E")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 10.0 ** (int(exponent or 0) - decimals)


# NOAA-S/T 76-1562: layer bases H_b of Table 4 [m'] with T [K], P [Pa], rho [kg/m^3] as printed in the
# standard (Table 4 pressures, Table I densities; T is the kinetic temperature, 186.87 K at 84.852 km').
LAYER_BASES = [
    (0.0, "288.150", "1.01325E+05", "1.2250E+00"),
    (11000.0, "216.650", "2.2632E+04", "3.6392E-01"),
    (20000.0, "216.650", "5.4748E+03", "8.8035E-02"),
    (32000.0, "228.650", "8.6801E+02", "1.3225E-02"),
    (47000.0, "270.650", "1.1090E+02", "1.4275E-03"),
    (51000.0, "270.650", "6.6938E+01", "8.6160E-04"),
    (71000.0, "214.650", "3.9564E+00", "6.4211E-05"),
    (84852.0, "186.87", "3.7338E-01", "6.958E-06"),
]

# NOAA-S/T 76-1562, Table I (geometric altitude, metric): z [km], T [K], P [Pa], rho [kg/m^3].
TABLE_I_UPPER = [
    (86.0, "186.87", "3.7338E-01", "6.958E-06"),
    (90.0, "186.87", "1.8359E-01", "3.416E-06"),
    (95.0, "188.42", "7.5966E-02", "1.393E-06"),
    (100.0, "195.08", "3.2011E-02", "5.604E-07"),
    (110.0, "240.00", "7.1042E-03", "9.708E-08"),
    (120.0, "360.00", "2.5382E-03", "2.222E-08"),
    (130.0, "469.27", "1.2505E-03", "8.152E-09"),
    (140.0, "559.63", "7.2028E-04", "3.831E-09"),
    (150.0, "634.39", "4.5422E-04", "2.076E-09"),
    (200.0, "854.56", "8.4736E-05", "2.541E-10"),
    (300.0, "976.01", "8.7704E-06", "1.916E-11"),
    (500.0, "999.24", "3.0236E-07", "5.215E-13"),
    (600.0, "999.85", "8.2130E-08", "1.137E-13"),
    (750.0, "999.99", "2.2599E-08", "1.788E-14"),
    (1000.0, "1000.00", "7.5138E-09", "3.561E-15"),
]

# Geometric altitudes [m] where a formula or the table changes: lower layer bases, Table 8 nodes (80-86 km),
# 86 km, the upper temperature segments, the eddy/flux/mean-molar-mass regime changes, 500 km.
BOUNDARIES = (
    [geometric(h) for h in (11e3, 20e3, 32e3, 47e3, 51e3, 71e3)]
    + [80e3 + 500.0 * k for k in range(12)]
    + [86e3, 91e3, 95e3, 97e3, 100e3, 110e3, 115e3, 120e3, 500e3, 1000e3]
)


@pytest.mark.parametrize("h, t, p, rho", LAYER_BASES)
def test_layer_bases_match_the_standard(h, t, p, rho):
    t_out, p_out, rho_out, _ = properties(geometric(h))
    assert abs(float(t_out) - float(t)) <= 0.5 * last_digit_unit(t)
    assert abs(float(p_out) - float(p)) <= last_digit_unit(p)
    assert abs(float(rho_out) - float(rho)) <= last_digit_unit(rho)


def test_sea_level_speed_of_sound():
    # Table I prints 340.29 m/s at 0 m.
    assert float(properties(0.0)[3]) == pytest.approx(340.29, abs=0.005)


def test_speed_of_sound_below_86_km_is_the_standards_formula():
    # a = sqrt(gamma R* T_M / M0) (eq. 50), with T_M = P M0 / (R* rho).
    z = jnp.linspace(-5e3, 85.9e3, 50)
    _, p, rho, a = properties(z)
    t_m = p * _us1976.M0 / (_us1976.R_STAR * rho)
    np.testing.assert_allclose(a, np.sqrt(1.4 * _us1976.R_STAR * t_m / _us1976.M0), rtol=1e-14)


def test_table_i_above_86_km():
    z = jnp.array([row[0] * 1e3 for row in TABLE_I_UPPER])
    t, p, rho, _ = properties(z)
    for k, (z_km, t_ref, p_ref, rho_ref) in enumerate(TABLE_I_UPPER):
        assert abs(float(t[k]) - float(t_ref)) <= 0.5 * last_digit_unit(t_ref), z_km
        assert float(p[k]) == pytest.approx(float(p_ref), rel=1e-4), z_km  # achieved: 6.2e-5
        # rho printed to four figures: every value rounds to the printed one (achieved: 3.1e-4 relative).
        assert abs(float(rho[k]) - float(rho_ref)) <= 0.5 * last_digit_unit(rho_ref), z_km


def test_below_sea_level_continues_layer_1():
    # Table I, first row (z = -5000 m): 320.676 K, 1.7776E+05 Pa, 1.9311E+00 kg/m^3.
    t, p, rho, _ = properties(-5000.0)
    assert abs(float(t) - 320.676) <= 0.0005
    assert abs(float(p) - 1.7776e5) <= 10.0
    assert abs(float(rho) - 1.9311) <= 1e-4


@pytest.mark.parametrize("z", BOUNDARIES)
def test_continuous_across_boundaries(z):
    below = np.array(properties(z - 1e-3))
    above = np.array(properties(z + 1e-3))
    np.testing.assert_allclose(below, above, rtol=1e-6)


def test_continuous_at_86_km_to_1e_6():
    below = np.array(properties(86e3 - 1e-6))
    at = np.array(properties(86e3))
    np.testing.assert_allclose(below, at, rtol=1e-6)


def test_150_km_step_is_the_standards_hydrogen_onset():
    # The standard switches atomic hydrogen on at 150 km: n(H)/n = 7.3e-6 (Table VIII), a step below
    # the printed precision; rho changes by less (H is light).
    below = np.array(properties(150e3 - 1e-6))
    above = np.array(properties(150e3))
    step = above / below - 1.0
    assert 6e-6 < step[1] < 8e-6
    assert 0.0 < step[2] < 1e-6


def test_jit_and_vmap_equal_a_loop():
    z = jnp.array([-4e3, 0.0, 5e3, 30e3, 60e3, 84e3, 86e3, 98e3, 115.5e3, 180e3, 650e3, 1000e3, 1.2e6])
    batched = jax.jit(jax.vmap(us1976_properties))(z)
    for k in range(z.size):
        single = us1976_properties(z[k])  # eager scalar call
        for out, ref in zip(batched, single):
            assert float(out[k]) == pytest.approx(float(ref), rel=1e-14, abs=0.0)  # rho ~ 1e-15 at 1000 km


@pytest.mark.parametrize(
    "z",
    [-3e3, 5.3e3, 15.2e3, 25.7e3, 40.1e3, 49.3e3, 60.4e3, 75.6e3, 83.3e3,
     88.3e3, 93.1e3, 96.2e3, 104.3e3, 112.7e3, 117.1e3, 135.3e3, 151.3e3, 312.3e3, 732.5e3, 1.1e6],
)
def test_density_gradient_matches_central_differences(z):
    step = 0.5  # [m]

    def central(h):
        return float((density(z + h) - density(z - h)) / (2.0 * h))

    richardson = (4.0 * central(0.5 * step) - central(step)) / 3.0  # truncation error O(step^4)
    # measured 2.7e-9 at worst (1100 km, rounding of rho ~ 1e-15 kg/m^3; below 150 km 1e-11 to 1e-10;
    # plain central differences: 2.2e-9, truncation)
    assert float(density_gradient(z)) == pytest.approx(richardson, rel=8e-9, abs=0.0)  # abs: approx's 1e-12 default


def test_gradients_are_finite_everywhere():
    exact = jnp.array(BOUNDARIES + [-5e3, 0.0, geometric(84852.0), 150e3])
    z = jnp.concatenate([exact, jnp.linspace(-5e3, 1.1e6, 301)])
    jac = jax.jit(jax.vmap(jax.jacfwd(us1976_properties)))(z)
    for d in jac:
        assert np.all(np.isfinite(d))


def test_shipped_table_matches_its_generator():
    pytest.importorskip("scipy")
    path = Path(__file__).resolve().parents[1] / "tools" / "make_us1976_upper_table.py"
    spec = importlib.util.spec_from_file_location("make_us1976_upper_table", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    rows = tool.build(tool.SEGMENTS)
    shipped = np.loadtxt(tool.OUTPUT, delimiter=",")
    # measured: bit-for-bit here (scipy DOP853 at rtol 1e-12); 1e-12 leaves room only for another platform's
    # rounding moving the generator's integration within its own tolerance
    np.testing.assert_allclose(rows, shipped, rtol=1e-12, atol=0.0)

"""Two-dimensional tables (:class:`Table2D`) and the α-dependent launch-vehicle aerodynamics they feed.

Table2D against a bilinear function (reproduced exactly), against SciPy's ``RegularGridInterpolator`` on random data,
its gradients and ``vmap``; its refusals, as a model and in a deck; :class:`LaunchVehicleAerodynamics` with a 2-D
normal-force slope and centre of pressure against the 1-D model and a hand computation; the 6DOF deck with a 2-D
``cn_alpha`` built (not flown: a flight compiles for 20+ s), its deck paths, and a Gauss-Markov profile refused on
a 2-D table. Nothing here compiles a flight.
"""

import dataclasses
import math
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from flightsim_jax import InputError, Table1D, Table2D
from flightsim_jax.dynamics.vector_field import air_data
from flightsim_jax.environment import AtmosphereOut
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.studies import dispersions as D
from flightsim_jax.studies.paths import deck_value, resolve, with_deck_value
from flightsim_jax.vehicle import LaunchVehicleAerodynamics
from flightsim_jax.vehicle.aerodynamics import total_angle_of_attack

BP1 = np.array([0.0, 0.6, 1.1, 2.0, 5.0])  # uneven cells in both variables
BP2 = np.array([0.0, 0.05, 0.15, 0.3])
COEF = (3.0, -0.3, 2.1, 0.45)  # z = a + b x1 + c x2 + d x1 x2, >= 1.5 on the table


def _bilinear(x1, x2):
    a, b, c, d = COEF
    return a + b * x1 + c * x2 + d * x1 * x2


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(20261221)


@pytest.fixture(scope="module")
def bilinear_table():
    return Table2D(BP1, BP2, _bilinear(BP1[:, None], BP2[None, :]), "bilinear")


@pytest.fixture(scope="module")
def points(rng):
    """Random points inside the grid (200)."""
    x1 = rng.uniform(BP1[0], BP1[-1], 200)
    x2 = rng.uniform(BP2[0], BP2[-1], 200)
    return x1, x2


_evaluate = jax.jit(jax.vmap(lambda t, x1, x2: t(x1, x2), in_axes=(None, 0, 0)))


def test_bilinear_function_reproduced_exactly_inside_and_held_outside(bilinear_table, points):
    """A bilinear ``z`` is its own bilinear interpolant: equal to rounding inside every cell (measured: 3.4e-16
    relative at most over 200 random points; asserted 1e-15); beyond the table each variable is clamped to its end
    breakpoint (end values held; the same bound); the grid's values exactly at its nodes."""
    outside = (np.array([-1.0, -0.1, 5.5, 9.0, 2.5, 0.3, -3.0, 7.0, 6.0]),  # beyond in x1, in x2, in both
               np.array([0.1, 0.2, 0.02, 0.25, -0.2, 0.9, -1.0, 0.5, -0.01]))
    nodes = [g.ravel() for g in np.meshgrid(BP1, BP2, indexing="ij")]
    x1, x2 = (np.concatenate(parts) for parts in zip(points, outside, nodes))  # one call: one compile
    got = np.asarray(_evaluate(bilinear_table, jnp.asarray(x1), jnp.asarray(x2)))
    want = _bilinear(np.clip(x1, BP1[0], BP1[-1]), np.clip(x2, BP2[0], BP2[-1]))
    inside = slice(0, points[0].size)
    assert np.max(np.abs(got[inside] - want[inside]) / np.abs(want[inside])) < 1e-15
    np.testing.assert_allclose(got[inside.stop:], want[inside.stop:], rtol=1e-15)
    np.testing.assert_array_equal(got[-nodes[0].size:], np.asarray(bilinear_table.values).ravel())


def test_equals_scipy_regular_grid_interpolator_on_random_data(rng, points):
    """Random values on the grid: Table2D equals ``RegularGridInterpolator(method="linear")`` inside it. Measured:
    4.4e-16 absolute, 1.7e-16 of the values' largest magnitude, at most (200 points); asserted 5e-16 of it."""
    values = rng.standard_normal((BP1.size, BP2.size))
    x1, x2 = points
    got = np.asarray(_evaluate(Table2D(BP1, BP2, values), jnp.asarray(x1), jnp.asarray(x2)))
    want = RegularGridInterpolator((BP1, BP2), values, method="linear")(np.stack([x1, x2], -1))
    assert np.max(np.abs(got - want)) < 5e-16 * np.max(np.abs(values))


def _cell_slope(values, x1, x2):
    """The analytic gradient ``(dz/dx1, dz/dx2)`` of the bilinear interpolant in the cell holding ``(x1, x2)``."""
    i = np.searchsorted(BP1, x1) - 1
    j = np.searchsorted(BP2, x2) - 1
    h1, h2 = BP1[i + 1] - BP1[i], BP2[j + 1] - BP2[j]
    s, t = (x1 - BP1[i]) / h1, (x2 - BP2[j]) / h2
    z00, z01, z10, z11 = values[i, j], values[i, j + 1], values[i + 1, j], values[i + 1, j + 1]
    return ((1 - t) * (z10 - z00) + t * (z11 - z01)) / h1, ((1 - s) * (z01 - z00) + s * (z11 - z10)) / h2


_gradient = jax.jit(jax.vmap(jax.grad(lambda t, x1, x2: t(x1, x2), argnums=(1, 2)), in_axes=(None, 0, 0)))


def test_gradient_is_the_cell_slope(rng, bilinear_table, points):
    """``jax.grad`` w.r.t. ``(x1, x2)`` is the cell's analytic slope: for the bilinear function ``(b + d x2,
    c + d x1)``, for random data the bilinear cell formula (both to 1e-13 relative of the largest slope); zero in a
    variable held beyond the table, the other's slope that of the end row or column."""
    x1, x2 = (jnp.asarray(np.concatenate([x, beyond])) for x, beyond in zip(points, ([7.0, 1.0], [0.1, -0.5])))
    d1, d2 = (np.asarray(g) for g in _gradient(bilinear_table, x1, x2))
    _, b, c, d = COEF
    n = points[0].size
    np.testing.assert_allclose(d1[:n], b + d * points[1], rtol=1e-13)
    np.testing.assert_allclose(d2[:n], c + d * points[0], rtol=1e-13)
    assert d1[n] == 0.0 and d2[n + 1] == 0.0
    np.testing.assert_allclose([d2[n], d1[n + 1]], [c + d * BP1[-1], b + d * BP2[0]], rtol=1e-13)
    values = rng.standard_normal((BP1.size, BP2.size))
    d1, d2 = (np.asarray(g)[:n] for g in _gradient(Table2D(BP1, BP2, values), x1, x2))
    w1, w2 = _cell_slope(values, *points)
    np.testing.assert_allclose(d1, w1, rtol=0, atol=1e-13 * np.max(np.abs(w1)))
    np.testing.assert_allclose(d2, w2, rtol=0, atol=1e-13 * np.max(np.abs(w2)))


def test_vmap_equals_a_python_loop(bilinear_table, points):
    x1, x2 = (jnp.asarray(x[:8]) for x in points)
    batched = np.asarray(jax.vmap(bilinear_table)(x1, x2))
    looped = np.array([float(bilinear_table(a, b)) for a, b in zip(x1, x2)])
    np.testing.assert_array_equal(batched, looped)


def test_bad_tables_refused_naming_the_field():
    with pytest.raises(InputError, match=r"cn\.breakpoints_2 must be strictly increasing; element 2"):
        Table2D(BP1, [0.0, 0.1, 0.1, 0.3], np.zeros((5, 4)), name="cn")
    with pytest.raises(InputError, match=r"cn\.values must have one row per breakpoint .* shape \(5, 4\) expected, "
                                         r"got \(4, 5\)"):
        Table2D(BP1, BP2, np.zeros((4, 5)), name="cn")
    with pytest.raises(InputError, match=r"cn\.breakpoints must be strictly increasing"):
        Table2D(BP1[::-1], BP2, np.zeros((5, 4)), name="cn")
    cn1, xcp, ca = (Table1D([0.0, 2.0], v, n) for v, n in (([2.0, 3.0], "cn"), ([-9.0, -8.0], "x_cp"),
                                                           ([0.3, 0.4], "ca")))
    ref = dict(area=jnp.asarray(21.0), length=jnp.asarray(3.05))
    with pytest.raises(InputError, match=r"LaunchVehicleAerodynamics\.cn_alpha total-angle-of-attack breakpoints "
                                         r"\(breakpoints_2\) must lie within \[0, pi\]"):
        LaunchVehicleAerodynamics(Table2D([0.0, 2.0], [0.0, 4.0], np.ones((2, 2))), xcp, ca, **ref)
    with pytest.raises(InputError, match=r"LaunchVehicleAerodynamics\.cn_alpha values must be >= 0"):
        LaunchVehicleAerodynamics(Table2D([0.0, 2.0], [0.0, 0.3], [[1.0, -1.0], [1.0, 1.0]]), xcp, ca, **ref)
    with pytest.raises(InputError, match=r"LaunchVehicleAerodynamics\.ca must be a Table1D against Mach \(got "
                                         r"Table2D\)"):
        LaunchVehicleAerodynamics(cn1, xcp, Table2D([0.0, 2.0], [0.0, 0.3], np.ones((2, 2))), **ref)


# --- the launch vehicle's aerodynamics with 2-D tables -----------------------------------------------------------

MACH_BP = [0.0, 0.8, 1.2, 3.0]
ALPHA_BP = [0.0, 0.05, 0.15, 0.4]  # [rad]
CN_1D, XCP_1D, CA_1D = [2.8, 3.0, 3.6, 3.1], [-12.0, -11.0, -13.0, -14.0], [0.3, 0.35, 0.6, 0.4]
CN_2D = np.array([[2.8, 2.9, 3.3, 4.4], [3.0, 3.1, 3.6, 4.8], [3.6, 3.7, 4.1, 5.0], [3.1, 3.2, 3.5, 4.2]])
XCP_2D = np.array([[-12.0, -11.8, -11.0, -10.0], [-11.0, -10.9, -10.2, -9.4], [-13.0, -12.7, -12.0, -11.0],
                   [-14.0, -13.8, -13.1, -12.2]])
S, L, CMQ, SOUND = 21.0, 42.0, -25.0, 300.0


def _aero(cn, xcp):
    return LaunchVehicleAerodynamics(cn, xcp, Table1D(MACH_BP, CA_1D, "ca"), jnp.asarray(S), jnp.asarray(L),
                                     jnp.asarray(CMQ))


@pytest.fixture(scope="module")
def call():
    def f(aero, v, w, cg):
        return aero(air_data(v, w, AtmosphereOut(jnp.asarray(0.3), jnp.asarray(0.0), jnp.asarray(0.0),
                                                 jnp.asarray(SOUND))), cg)

    return jax.jit(f)


AIR_STATES = [  # (air-relative velocity [m/s], body rate relative to the air [rad/s]), body axes
    ([300.0, 0.0, 0.0], [0.1, 0.02, -0.01]),  # α_t = 0
    ([280.0, 0.0, 21.0], [0.0, 0.0, 0.0]),  # pitch plane, α_t = 4.3 deg
    ([280.0, -60.0, 90.0], [0.3, 0.05, -0.02]),  # α_t = 21 deg, yaw and pitch
    ([420.0, 30.0, -15.0], [0.0, -0.1, 0.1]),  # supersonic
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),  # no air-relative motion (the pad)
    ([-40.0, 5.0, 0.0], [0.0, 0.0, 0.0]),  # tail first: α_t near 180 deg, beyond the table
]


def test_alpha_constant_table_equals_the_mach_table_bit_for_bit(call):
    """A Table2D whose rows are constant in α_t gives the Table1D model's force and moment exactly."""
    one = _aero(Table1D(MACH_BP, CN_1D, "cn"), Table1D(MACH_BP, XCP_1D, "x_cp"))
    flat = lambda v: np.repeat(np.asarray(v)[:, None], len(ALPHA_BP), 1)  # noqa: E731
    two = _aero(Table2D(MACH_BP, ALPHA_BP, flat(CN_1D), "cn"), Table2D(MACH_BP, ALPHA_BP, flat(XCP_1D), "x_cp"))
    cg = jnp.asarray([-21.0, 0.03, -0.02])
    for v, w in AIR_STATES:
        a, b = call(one, jnp.asarray(v), jnp.asarray(w), cg), call(two, jnp.asarray(v), jnp.asarray(w), cg)
        np.testing.assert_array_equal(np.asarray(a.force_body), np.asarray(b.force_body))
        np.testing.assert_array_equal(np.asarray(a.moment_body), np.asarray(b.moment_body))


def _hand_bilinear(values, mach, alpha):
    """The bilinear interpolant written out: cell fractions ``s`` (Mach), ``t`` (α_t) and the four corners."""
    i = min(np.searchsorted(MACH_BP, mach) - 1, len(MACH_BP) - 2)
    j = min(np.searchsorted(ALPHA_BP, alpha) - 1, len(ALPHA_BP) - 2)
    s = (mach - MACH_BP[i]) / (MACH_BP[i + 1] - MACH_BP[i])
    t = (alpha - ALPHA_BP[j]) / (ALPHA_BP[j + 1] - ALPHA_BP[j])
    return ((1 - s) * (1 - t) * values[i, j] + (1 - s) * t * values[i, j + 1] + s * (1 - t) * values[i + 1, j]
            + s * t * values[i + 1, j + 1])


def test_alpha_dependent_tables_against_a_hand_computation(call):
    """α-dependent C_Nα and x_cp against NumPy: ``α_t = atan2(hypot(v, w), u)``, coefficients by the bilinear
    formula at (M, α_t), ``(Y, Z) = -qbar S C_Nα(M, α_t) (v, w) / V``, moment ``(x_cp - cg) x F`` plus the damping
    ``qbar S l^2 C_mq (q, r) / (2V)``, and ``|N| = qbar S C_Nα sin α_t``, at α_t = 4.3, 21 and 4.6 deg. Measured:
    2.8e-16 of each vector's largest component at most (|N|: 1.2e-16 relative); asserted 1e-15 (5e-16)."""
    aero = _aero(Table2D(MACH_BP, ALPHA_BP, CN_2D, "cn"), Table2D(MACH_BP, ALPHA_BP, XCP_2D, "x_cp"))
    cg = np.array([-21.0, 0.03, -0.02])
    for v, w in AIR_STATES[1:4]:
        v, w = np.asarray(v), np.asarray(w)
        V = np.linalg.norm(v)
        mach, alpha_t, qs = V / SOUND, math.atan2(math.hypot(v[1], v[2]), v[0]), 0.5 * 0.3 * V**2 * S
        cn, xcp = _hand_bilinear(CN_2D, mach, alpha_t), _hand_bilinear(XCP_2D, mach, alpha_t)
        force = np.concatenate([[-qs * np.interp(mach, MACH_BP, CA_1D)], -qs * cn * v[1:] / V])
        moment = np.cross(np.array([xcp, 0.0, 0.0]) - cg, force)
        moment[1:] += qs * L**2 * CMQ * w[1:] / (2 * V)
        out = call(aero, jnp.asarray(v), jnp.asarray(w), jnp.asarray(cg))
        np.testing.assert_allclose(np.asarray(out.force_body), force, rtol=0, atol=1e-15 * np.max(np.abs(force)))
        np.testing.assert_allclose(np.asarray(out.moment_body), moment, rtol=0, atol=1e-15 * np.max(np.abs(moment)))
        np.testing.assert_allclose(np.linalg.norm(np.asarray(out.force_body)[1:]), qs * cn * math.sin(alpha_t),
                                   rtol=5e-16)


def test_finite_gradient_at_zero_angle_of_attack(call):
    """At α_t = 0 (and at zero airspeed) the total angle of attack and the force and moment have finite gradients
    w.r.t. the air-relative velocity (forward and reverse mode); there the normal force's derivative along the
    crossflow, ``-qbar S C_Nα(M, 0) / V``, equals a central difference (step 1e-5 m/s: 1e-8 relative)."""
    aero = _aero(Table2D(MACH_BP, ALPHA_BP, CN_2D, "cn"), Table2D(MACH_BP, ALPHA_BP, XCP_2D, "x_cp"))
    atm = AtmosphereOut(jnp.asarray(0.3), jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(SOUND))
    cg, w = jnp.asarray([-21.0, 0.0, 0.0]), jnp.zeros(3)
    out = lambda u: (total_angle_of_attack(u), aero(air_data(u, w, atm), cg))  # noqa: E731
    jacobians = jax.jit(lambda u: (jax.jacfwd(out)(u), jax.jacrev(out)(u)))
    for v in ([300.0, 0.0, 0.0], [0.0, 0.0, 0.0]):
        assert float(total_angle_of_attack(jnp.asarray(v))) == 0.0
        for leaf in jax.tree.leaves(jacobians(jnp.asarray(v))):
            assert np.all(np.isfinite(np.asarray(leaf))), v
    v0, h = np.array([300.0, 0.0, 0.0]), 1e-5
    (_, fm), _ = jacobians(jnp.asarray(v0))
    fz = lambda dw: float(call(aero, jnp.asarray(v0 + [0.0, 0.0, dw]), w, cg).force_body[2])  # noqa: E731
    qs_v = 0.5 * 0.3 * 300.0 * S  # qbar S / V
    assert float(fm.force_body[2, 2]) == pytest.approx(-qs_v * _hand_bilinear(CN_2D, 1.0, 0.0), rel=1e-15)
    assert float(fm.force_body[2, 2]) == pytest.approx((fz(h) - fz(-h)) / (2 * h), rel=1e-7)


# --- decks -----------------------------------------------------------------------------------------------------

DECK_6DOF = resources.files("flightsim_jax").joinpath("missions/four_stage_6dof.toml")
MACH_DECK = [0.0, 0.9, 1.3, 3.0, 10.0]
ALPHA_DEG = [0.0, 4.0, 10.0, 20.0]
CN_DECK = [[2.2, 2.3, 2.7, 3.5], [2.6, 2.7, 3.1, 4.0], [3.0, 3.1, 3.5, 4.3], [2.4, 2.5, 2.8, 3.4],
           [2.1, 2.2, 2.4, 3.0]]


@pytest.fixture(scope="module")
def spec6():
    return load_deck(DECK_6DOF)


def _with_table(spec, name, table):
    return dataclasses.replace(spec, tables={**spec.tables, name: table})


@pytest.fixture(scope="module")
def spec2d(spec6):
    """The 6DOF deck with the launch stack's normal-force slope against Mach and α_t (degrees in the deck)."""
    return _with_table(spec6, "cn_alpha_launch", {"breakpoints": MACH_DECK, "breakpoints_2_deg": ALPHA_DEG,
                                                  "values": CN_DECK})


@pytest.fixture(scope="module")
def program2d(spec2d):
    return build_mission(spec2d)


def test_deck_with_a_2d_normal_force_slope_builds(spec2d, program2d, nothing_compiles):
    """The built Program's aerodynamics candidate holds the Table2D (angles in radians), in the first event's
    models and, stacked over the events, in the data region."""
    aero = program2d.models.aerodynamics
    assert isinstance(aero, LaunchVehicleAerodynamics) and isinstance(aero.cn_alpha, Table2D)
    assert isinstance(aero.x_cp, Table1D) and aero.cn_alpha.name == "tables.cn_alpha_launch"
    np.testing.assert_array_equal(np.asarray(aero.cn_alpha.breakpoints_2), np.deg2rad(ALPHA_DEG))
    np.testing.assert_array_equal(np.asarray(aero.cn_alpha.values), CN_DECK)
    stacked = program2d.table.aerodynamics.cn_alpha
    assert isinstance(stacked, Table2D) and stacked.values.shape == (len(spec2d.events), 5, 4)


def _refusal(spec, *fragments):
    with pytest.raises(InputError) as err:
        build_mission(spec)
    for f in fragments:
        assert f in str(err.value), str(err.value)


def test_deck_2d_table_refusals(spec6, spec2d, nothing_compiles):
    table = spec2d.tables["cn_alpha_launch"]
    _refusal(_with_table(spec6, "cn_alpha_launch", {**table, "breakpoints_2": [0.0, 0.1, 0.2, 0.3]}),
             "tables.cn_alpha_launch.breakpoints_2_deg: give breakpoints_2 or breakpoints_2_deg, not both")
    _refusal(_with_table(spec6, "cn_alpha_launch", {**table, "breakpoints_2_deg": [0.0, 4.0, 4.0, 20.0]}),
             "tables.cn_alpha_launch.breakpoints_2_deg must be strictly increasing")
    _refusal(_with_table(spec6, "cn_alpha_launch", {**table, "values": CN_DECK[:4]}),
             "tables.cn_alpha_launch.values must have one row per breakpoint", "(5, 4) expected, got (4, 4)")
    bad_key = {k: v for k, v in table.items() if k != "breakpoints_2_deg"} | {"breakpoint_2_deg": ALPHA_DEG}
    _refusal(_with_table(spec6, "cn_alpha_launch", bad_key), "tables.cn_alpha_launch.breakpoint_2_deg: unknown key",
             "did you mean 'breakpoints_2_deg'?")
    _refusal(_with_table(spec6, "cn_alpha_launch", {**table, "breakpoints_2_deg": [0.0, 4.0, 10.0, 200.0]}),
             "events[0] (E1).aerodynamics.cn_alpha: total-angle-of-attack breakpoints (breakpoints_2) must lie within "
             "[0, pi] rad", "(in tables.cn_alpha_launch)")
    # a 2-D table where a field takes only a 1-D one: shared, and inline
    _refusal(_with_table(spec6, "ca_launch", table), "events[0] (E1).aerodynamics.ca: expected a 1-D table",
             "(LaunchVehicleAerodynamics.ca is tabulated against one variable), got a 2-D table (tables.ca_launch)")
    _refusal(_with_table(spec6, "wind", {"breakpoints": [0.0, 1e4], "breakpoints_2": [0.0, 1.0],
                                         "values": [[0.0, 0.0], [1.0, 1.0]]}),
             "events[0] (E1).wind.profile: expected a 1-D table", "TabulatedWind.profile")
    e1 = spec6.events[0]
    aero_in = dataclasses.replace(e1.inputs["aerodynamics"], params={**e1.inputs["aerodynamics"].params, "ca": table})
    inline = dataclasses.replace(spec6, events=(dataclasses.replace(e1, inputs={**e1.inputs, "aerodynamics": aero_in}),
                                                *spec6.events[1:]))
    _refusal(inline, "events[0] (E1).aerodynamics.ca: expected a 1-D table", "got a 2-D table, with breakpoints_2")
    # 1-D at one event, 2-D at a later one: the events' values cannot stack
    _refusal(_with_table(spec6, "x_cp_core", {"breakpoints": MACH_DECK, "breakpoints_2_deg": ALPHA_DEG,
                                              "values": (-np.asarray(CN_DECK) * 4).tolist()}),
             "aerodynamics.x_cp: a table that events set must keep its kind at every event")
    # ... and its number of breakpoints (E3 sets x_cp from a 3-point table where the launch table had 9)
    _refusal(_with_table(spec6, "x_cp_core", {"breakpoints": [0.0, 1.0, 10.0], "values": [-9.0, -7.5, -10.0]}),
             "events[2] (E3).aerodynamics.x_cp.breakpoints: shape (3,) here, (9,) at events[1] (E2): a parameter "
             "keeps its shape from event to event")


def test_deck_paths_of_a_2d_table(spec2d, program2d, nothing_compiles):
    """``tables.NAME.values`` is the (n1, n2) array, ``values[i]`` its element i row-major, and
    ``.breakpoints_2_deg`` the angles; resolving ``values[6]`` (row 1, column 2) finds the Program leaf it feeds,
    with coefficient 1 at that element of every event row."""
    path = "tables.cn_alpha_launch.values"
    np.testing.assert_array_equal(deck_value(spec2d, path), CN_DECK)
    assert float(deck_value(spec2d, path + "[6]")) == CN_DECK[1][2]
    np.testing.assert_array_equal(deck_value(spec2d, "tables.cn_alpha_launch.breakpoints_2_deg"), ALPHA_DEG)
    changed = with_deck_value(spec2d, path + "[6]", 3.25).tables["cn_alpha_launch"]["values"]
    assert changed[1][2] == 3.25 and np.sum(np.asarray(changed) != np.asarray(CN_DECK)) == 1
    with pytest.raises(InputError, match=r"tables\.ca_launch\.breakpoints_2: the table has values, breakpoints, "
                                         r"not 'breakpoints_2'"):
        deck_value(spec2d, "tables.ca_launch.breakpoints_2")
    res = resolve(spec2d, [path + "[6]"], program2d)
    (fed,) = res.fed
    assert any("aerodynamics.cn_alpha.values" in k for k in fed), fed
    moved = program2d.table.aerodynamics.cn_alpha.values + 0.0
    applied = res.apply(program2d, [jnp.asarray(CN_DECK[1][2] + 0.5)])
    delta = np.asarray(applied.table.aerodynamics.cn_alpha.values - moved)
    assert np.all(delta[:, 1, 2] == 0.5) and np.count_nonzero(delta) == delta.shape[0]
    assert float(applied.models.aerodynamics.cn_alpha.values[1, 2]) == CN_DECK[1][2] + 0.5


def test_gauss_markov_profile_refuses_a_2d_table(spec2d, monkeypatch, nothing_compiles):
    """A Gauss-Markov profile runs over one variable's breakpoints: on a 2-D table it is refused, naming the
    dispersion's path, before any path is resolved (so before any build or compile)."""

    def refuse(*args, **kwargs):
        raise AssertionError("resolve was reached")

    with monkeypatch.context() as m:
        m.setattr(D, "resolve", refuse)
        with pytest.raises(InputError) as err:
            D.prepare(spec2d, [D.GaussMarkovProfile("tables.cn_alpha_launch.values", sigma=0.05,
                                                    correlation_length=1.0)])
    assert str(err.value).startswith("dispersions[0].path: a gauss_markov profile runs over one table variable")
    assert "tables.cn_alpha_launch.values belongs to a 2-D table" in str(err.value)

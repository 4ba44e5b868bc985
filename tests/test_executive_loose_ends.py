"""The executive's loose ends: ``orbits`` as an output quantity, the event root finder's known iteration count,
constant-step integration, stage jettison only where the mass model has stages, ``Switch`` forwarding, and
every registry model final."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive.phase import EVENT_ROOT_FINDER
from flightsim_jax.executive.switch import Switch
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec
from flightsim_jax.registry import MODELS
from flightsim_jax.vehicle.mass import RigidMass, StagedMass

MU = 3.986004418e14  # [m^3/s^2]
R0 = 7.0e6  # circular orbit radius [m]
PERIOD = 2.0 * math.pi * math.sqrt(R0**3 / MU)  # [s]


def _circular_orbit_spec(**solver):
    """A circular two-body orbit (point-mass gravity, non-rotating Earth), ending after 2.6 revolutions."""
    start = EventSpec("start", inputs={"earth": SlotInput("wgs84", {"omega": 0.0}),
                                       "gravity": SlotInput("point_mass", {"gm": MU})})
    end = EventSpec("end", criteria=(CriterionSpec("orbits", 2.6, "rising", 0.01),))
    return MissionSpec(
        "circle", initial=dict(latitude_deg=0.0, longitude_deg=0.0, altitude_m=R0 - 6378137.0, mass_kg=100.0,
                               speed=math.sqrt(MU / R0), flight_path_angle_deg=0.0, heading_deg=90.0),
        events=(start, end), output=OutputSpec(dt=PERIOD / 4, quantities=("orbits", "time")),
        solver=SolverSpec(**{"solver": "dopri8", "rtol": 1e-12, "atol": 1e-9, "t_max": 4 * PERIOD, **solver}))


@pytest.fixture(scope="module")
def circle():
    program = build_mission(_circular_orbit_spec())
    return program, jax.device_get(run_mission(program))


def test_orbits_is_an_output_quantity(circle):
    """On a circle the radius vector turns uniformly: orbits = t / period at every grid point, and the end event
    comes at the time Kepler gives. Measured: 3.9e-12 on the grid (the integration error of dopri8 at rtol 1e-12
    over 2.5 revolutions); the end event (2.6 orbits) at 2.6 periods to 1.7e-12 relative."""
    program, res = circle
    assert int(res.status) == 0
    t = np.asarray(res.history["time"])
    orbits = np.asarray(res.history["orbits"])
    flying = np.isfinite(orbits)
    assert flying.sum() == 11  # grid points 0, T/4, ..., 2.5 T
    np.testing.assert_allclose(orbits[flying], t[flying] / PERIOD, rtol=0, atol=1.2e-11)
    assert abs(float(res.event_time[1]) / (2.6 * PERIOD) - 1.0) < 5e-12  # measured 1.7e-12


def test_orbits_needs_the_integrated_angle():
    """Outside a mission (no integrated angular-rate extra), ``orbits`` is not offered."""
    from flightsim_jax.dynamics import Models, initial_state
    from flightsim_jax.executive.phase import available_quantities

    y0 = initial_state(Models().earth, latitude_deg=0.0, longitude_deg=0.0, altitude_m=0.0, mass_kg=1.0,
                       velocity_ned=(0.0, 0.0, 0.0))
    assert "orbits" not in available_quantities(Models(), y0)
    assert "semi_major_axis" in available_quantities(Models(), y0)


def test_state_quantities_are_quantities_like_any_other():
    """Targeting's circle conditions, ``radial_velocity`` and ``horizontal_velocity`` (functions of the ECI state,
    :data:`~flightsim_jax.executive.quantities.STATE_QUANTITIES`), are quantities criteria and outputs can name: from
    r = (R, 0, 0) and a velocity V at a flight-path angle of 30 deg in the x-y plane they are V sin 30 deg and
    V cos 30 deg, and the vector field's ``radius`` is R, to a few roundings (8 eps V: a dot product, a norm and a
    division, each within 2 eps)."""
    from flightsim_jax.dynamics import Models
    from flightsim_jax.dynamics.state import State
    from flightsim_jax.dynamics.vector_field import evaluate, flatten_outputs
    from flightsim_jax.executive.phase import available_quantities
    from flightsim_jax.executive.quantities import quantity_value

    speed, gamma = 7500.0, math.radians(30.0)
    y = State(r=jnp.array([R0, 0.0, 0.0]), v=jnp.array([speed * math.sin(gamma), speed * math.cos(gamma), 0.0]),
              q=jnp.array([1.0, 0.0, 0.0, 0.0]), w=jnp.zeros(3), m=jnp.asarray(100.0))
    models = Models()
    assert {"radial_velocity", "horizontal_velocity", "radius"} <= set(available_quantities(models, y))
    t = jnp.zeros(())
    _, out = evaluate(t, y, models)
    value = {n: float(quantity_value(n, t, y, out, flatten_outputs(out), models))
             for n in ("radial_velocity", "horizontal_velocity", "radius")}
    eps = np.finfo(float).eps
    assert abs(value["radial_velocity"] - speed * math.sin(gamma)) <= 8 * eps * speed
    assert abs(value["horizontal_velocity"] - speed * math.cos(gamma)) <= 8 * eps * speed
    assert abs(value["radius"] - R0) <= 2 * eps * R0


def test_raan_is_the_node_of_the_plane():
    """``raan`` (and ``inclination``) of a state in the plane of ``orbit_normal(i, raan)``, 40 deg along it from
    the ascending node: the plane's own angles, to a few roundings (a cross product and an arctan2: 8 eps rad)."""
    from flightsim_jax.dynamics import Models
    from flightsim_jax.dynamics.state import State
    from flightsim_jax.dynamics.vector_field import evaluate, flatten_outputs
    from flightsim_jax.gnc.peg import orbit_normal
    from flightsim_jax.executive.quantities import quantity_value

    inclination, raan, u = math.radians(97.4), math.radians(211.0), math.radians(40.0)
    node = np.array([math.cos(raan), math.sin(raan), 0.0])
    n = np.asarray(orbit_normal(inclination, raan))
    along = np.cross(n, node)
    r = R0 * (math.cos(u) * node + math.sin(u) * along)
    v = 7600.0 * (-math.sin(u) * node + math.cos(u) * along)
    y = State(r=jnp.asarray(r), v=jnp.asarray(v), q=jnp.array([1.0, 0.0, 0.0, 0.0]), w=jnp.zeros(3),
              m=jnp.asarray(100.0))
    models, t = Models(), jnp.zeros(())
    _, out = evaluate(t, y, models)
    value = {q: float(quantity_value(q, t, y, out, flatten_outputs(out), models)) for q in ("raan", "inclination")}
    eps = np.finfo(float).eps
    assert abs(math.remainder(value["raan"] - raan, 2 * math.pi)) <= 8 * eps
    assert abs(value["inclination"] - inclination) <= 8 * eps


def test_event_bisection_has_a_known_iteration_count():
    """A criterion that jumps through zero (no |g| < atol anywhere): optimistix's own Bisection, which also waits
    for |g| < atol, runs to its iteration limit; the event root finder stops on the bracket width after
    ceil(log2(W / tol)) iterations and brackets the jump to its tolerance."""
    jump, lower, upper = 1.2345678, 0.0, 2.0

    def g(t, _):
        return jnp.where(t < jump, 1.0, -1.0)  # falls through zero at the jump (flip=True convention)

    tol = EVENT_ROOT_FINDER.atol + EVENT_ROOT_FINDER.rtol * jump
    budget = math.ceil(math.log2((upper - lower) / tol)) + 1
    ours = optx.root_find(g, EVENT_ROOT_FINDER, y0=jnp.asarray(upper), options=dict(lower=lower, upper=upper),
                          max_steps=budget, throw=False)
    assert ours.result == optx.RESULTS.successful
    assert int(ours.stats["num_steps"]) <= budget
    assert abs(float(ours.value) - jump) <= tol
    theirs = optx.root_find(g, optx.Bisection(rtol=EVENT_ROOT_FINDER.rtol, atol=EVENT_ROOT_FINDER.atol, flip=True),
                            y0=jnp.asarray(upper), options=dict(lower=lower, upper=upper), max_steps=budget,
                            throw=False)
    assert theirs.result == optx.RESULTS.nonlinear_max_steps_reached


def test_fixed_step_takes_the_steps_it_is_given():
    """``solver.fixed_step``: the phase takes ceil(duration / dt) steps of the given size (the last one cut at the
    event), and the event time is still root-found exactly: 2.6 periods to 1e-9 relative at dt = 20 s with an
    8th-order solver (measured 1e-11)."""
    dt = 20.0
    program = build_mission(_circular_orbit_spec(fixed_step=dt, max_steps=10_000))
    res = jax.device_get(run_mission(program))
    assert int(res.status) == 0
    t_end = float(res.event_time[1])
    assert int(res.log.steps[1]) == math.ceil(t_end / dt)
    assert abs(t_end / (2.6 * PERIOD) - 1.0) < 1e-9


def test_fixed_step_must_be_positive():
    with pytest.raises(InputError, match=r"solver\.fixed_step: expected a number > 0, got -1\.0"):
        build_mission(_circular_orbit_spec(fixed_step=-1.0))


def test_jettison_needs_a_mass_model_with_stages():
    spec = _circular_orbit_spec()
    events = (spec.events[0], EventSpec("end", criteria=spec.events[1].criteria, jettison=True))
    import dataclasses

    with pytest.raises(InputError, match=r"events\[1\] \(end\)\.jettison: the mass model in force \('null'\) "
                                         r"has no stages"):
        build_mission(dataclasses.replace(spec, events=events))


def test_switch_forwards_only_methods_every_candidate_has():
    staged = StagedMass(jnp.asarray([10.0, 5.0]), jnp.asarray([100.0, 50.0]), jnp.asarray(1.0))
    rigid = RigidMass(jnp.eye(3))
    switch = Switch((staged, rigid), jnp.asarray(1, jnp.int32))
    assert float(switch.jettison(jnp.asarray(7.0))) == 7.0  # the rigid body has nothing to drop
    assert float(Switch((staged, rigid), jnp.asarray(0, jnp.int32)).jettison(jnp.asarray(0.0))) == 1.0 + 5.0 + 50.0
    with pytest.raises(AttributeError, match=r"'liftoff_mass' is not a method of \['RigidMass'\]"):
        switch.liftoff_mass


@pytest.mark.parametrize("slot", sorted(MODELS))
def test_registry_models_are_final(slot):
    """STYLE: every concrete model is final (``typing.final``); extend by wrapping, not subclassing."""
    for name, cls in MODELS[slot].items():
        assert getattr(cls, "__final__", False), f"{slot}.{name}: {cls.__name__} is not marked @final"


def test_perturbed_together_gives_every_leaf_a_tangent_and_changes_nothing():
    """:func:`~flightsim_jax.executive.trajectory.perturbed_together` exists so that a loop's derivative fixpoint
    sees every carry leaf perturbed from the first round: a constant leaf (a zero history) gets a real tangent, not
    a symbolic zero, while its value and its derivative stay exactly zero, even when a source is infinite (a
    ``0 * source`` term would be NaN there)."""
    from jax.custom_derivatives import SymbolicZero

    from flightsim_jax.executive.trajectory import perturbed_together

    symbolic = []  # per differentiated call of `record`: was its tangent a symbolic zero?

    @jax.custom_jvp
    def record(history):
        return history

    def record_jvp(primals, tangents):
        symbolic.append(isinstance(tangents[0], SymbolicZero))
        return primals[0], jnp.zeros_like(primals[0]) if symbolic[-1] else tangents[0]

    record.defjvp(record_jvp, symbolic_zeros=True)

    def flight(t, together):
        carry = (t, jnp.zeros(3))
        t, history = perturbed_together(carry, jnp.asarray(jnp.inf)) if together else carry
        return t, record(history)

    reached = {}
    for together in (False, True):
        symbolic.clear()
        (t, history), (dt, dhistory) = jax.jvp(lambda t: flight(t, together), (2.0,), (1.0,))
        reached[together] = list(symbolic)
        assert float(t) == 2.0 and float(dt) == 1.0
        np.testing.assert_array_equal(history, np.zeros(3))
        np.testing.assert_array_equal(dhistory, np.zeros(3))
    # unperturbed, the history is a constant (JAX does not differentiate `record` at all); perturbed, it has a tangent
    assert reached == {False: [], True: [False]}

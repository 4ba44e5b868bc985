"""Bad inputs are refused with the library's own error, naming the field, before anything is compiled."""

import os
import traceback

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flightsim_jax as fs
from flightsim_jax import Float64Error, InputError
from flightsim_jax.environment import EllipsoidalEarth
from flightsim_jax.executive import phase
from flightsim_jax.vehicle import ConstantDrag, RigidMass, RocketEngine

PACKAGE_DIR = os.path.dirname(fs.__file__)
EARTH = EllipsoidalEarth()


@pytest.fixture
def no_solve(monkeypatch):
    """Make any attempt to trace/compile the solve fail loudly: errors must come before it."""

    def forbidden(*args, **kwargs):
        raise AssertionError("simulate reached the compiled solve before refusing the input")

    monkeypatch.setattr(phase, "_solve", forbidden)


def _good_state(**overrides):
    fields = dict(r=jnp.array([7.0e6, 0.0, 0.0]), v=jnp.array([0.0, 7.5e3, 0.0]), q=jnp.array([1.0, 0.0, 0.0, 0.0]),
                  w=jnp.zeros(3), m=jnp.asarray(100.0))
    fields.update(overrides)
    return fs.State(**fields)


def _raises(exc_type, field, fn):
    """``fn()`` raises exactly ``exc_type`` whose message contains ``field``, raised by library code (not from
    inside a JAX transformation)."""
    with pytest.raises(exc_type) as info:
        fn()
    assert type(info.value) is exc_type
    assert field in str(info.value), str(info.value)
    innermost = traceback.extract_tb(info.value.__traceback__)[-1]
    assert os.path.abspath(innermost.filename).startswith(os.path.abspath(PACKAGE_DIR)), innermost
    assert not any("jax/_src/interpreters" in f.filename for f in traceback.extract_tb(info.value.__traceback__))
    return info.value


def test_good_inputs_are_accepted(no_solve):
    """The same builders accept the good values (so the refusals below are about the bad field only)."""
    fs.initial_state(EARTH, latitude_deg=45.0, longitude_deg=10.0, altitude_m=0.0, mass_kg=1.0,
                     velocity_ned=jnp.zeros(3))
    RocketEngine(jnp.asarray(1000.0), jnp.asarray(300.0))
    ConstantDrag(jnp.asarray(0.3), jnp.asarray(1.0))
    RigidMass(jnp.eye(3))
    fs.Table1D([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    fs.criterion("altitude", 0.0, "falling")
    with pytest.raises(AssertionError, match="compiled solve"):  # a good state passes every check
        fs.simulate(fs.Models(), _good_state(), 10.0)


@pytest.mark.parametrize("mass", [-1.0, 0.0])
def test_negative_initial_mass(mass):
    _raises(InputError, "mass_kg", lambda: fs.initial_state(
        EARTH, latitude_deg=0.0, longitude_deg=0.0, altitude_m=0.0, mass_kg=mass, velocity_ned=jnp.zeros(3)))


def test_negative_state_mass(no_solve):
    _raises(InputError, "initial state.m", lambda: fs.simulate(fs.Models(), _good_state(m=jnp.asarray(-5.0)), 10.0))


@pytest.mark.parametrize("field,kwargs", [
    ("RocketEngine.thrust_vac", dict(thrust_vac=jnp.asarray(-1000.0), isp_vac=jnp.asarray(300.0))),
    ("RocketEngine.isp_vac", dict(thrust_vac=jnp.asarray(1000.0), isp_vac=jnp.asarray(-300.0))),
])
def test_negative_rocket_engine(field, kwargs):
    _raises(InputError, field, lambda: RocketEngine(**kwargs))


def test_negative_drag_area():
    _raises(InputError, "ConstantDrag.area", lambda: ConstantDrag(jnp.asarray(0.3), jnp.asarray(-1.0)))


def test_negative_inertia():
    _raises(InputError, "RigidMass.inertia", lambda: RigidMass(jnp.diag(jnp.array([1.0, -2.0, 3.0]))))


def test_wrong_shape_quaternion(no_solve):
    _raises(InputError, "initial state.q", lambda: fs.simulate(
        fs.Models(), _good_state(q=jnp.array([1.0, 0.0, 0.0])), 10.0))


def test_non_unit_quaternion(no_solve):
    err = _raises(InputError, "initial state.q", lambda: fs.simulate(
        fs.Models(), _good_state(q=jnp.array([1.0, 0.1, 0.0, 0.0])), 10.0))
    assert "unit" in str(err)


@pytest.mark.parametrize("lat", [90.5, -91.0])
def test_latitude_out_of_range(lat):
    _raises(InputError, "latitude_deg", lambda: fs.initial_state(
        EARTH, latitude_deg=lat, longitude_deg=0.0, altitude_m=0.0, mass_kg=1.0, velocity_ned=jnp.zeros(3)))


@pytest.mark.parametrize("bp", [[0.0, 2.0, 1.0], [0.0, 1.0, 1.0]])
def test_table_breakpoints_not_increasing(bp):
    _raises(InputError, "thrust_curve.breakpoints", lambda: fs.Table1D(bp, [1.0, 2.0, 3.0], name="thrust_curve"))


def test_unknown_output_name(no_solve):
    err = _raises(InputError, "simulate.outputs", lambda: fs.simulate(
        fs.Models(), _good_state(), 10.0, outputs=("altitude", "altitud_typo")))
    assert "altitud_typo" in str(err)


def test_unknown_stop_quantity(no_solve):
    err = _raises(InputError, "simulate.stop.quantity", lambda: fs.simulate(
        fs.Models(), _good_state(), 10.0, stop=fs.criterion("no_such_quantity", 0.0)))
    assert "no_such_quantity" in str(err)


@pytest.mark.parametrize("name", ["r", "v", "w"])
def test_nan_in_state(no_solve, name):
    bad = {name: jnp.array([0.0, jnp.nan, 0.0]) + (jnp.array([7.0e6, 0.0, 0.0]) if name == "r" else 0.0)}
    _raises(InputError, f"initial state.{name}", lambda: fs.simulate(fs.Models(), _good_state(**bad), 10.0))


def test_nan_in_initial_state_builder():
    _raises(InputError, "altitude_m", lambda: fs.initial_state(
        EARTH, latitude_deg=0.0, longitude_deg=0.0, altitude_m=np.nan, mass_kg=1.0, velocity_ned=jnp.zeros(3)))


def test_unknown_criterion_direction():
    err = _raises(InputError, "criterion.direction", lambda: fs.criterion("altitude", 0.0, "sideways"))
    assert "sideways" in str(err)


def test_float64_disabled_is_refused(no_solve):
    models, y0 = fs.Models(), _good_state()
    try:
        jax.config.update("jax_enable_x64", False)
        err = _raises(Float64Error, "float64", lambda: fs.simulate(models, y0, 10.0))
        assert "jax_enable_x64" in str(err)
    finally:
        jax.config.update("jax_enable_x64", True)
    assert jax.config.jax_enable_x64
    assert jnp.asarray(1.0).dtype == jnp.float64


def test_fast_cpu_compile_flags_join_xla_flags_unless_set():
    """Importing the package added XLA's flags for faster CPU compiles to this process's ``XLA_FLAGS``; the helper
    keeps other flags, and a flag the variable sets already (either way) is left as given."""
    from flightsim_jax._config import FAST_CPU_COMPILE_FLAGS, use_fast_cpu_compiles

    assert set(FAST_CPU_COMPILE_FLAGS) <= set(os.environ["XLA_FLAGS"].split())
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    use_fast_cpu_compiles(env)
    assert env["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=2", *FAST_CPU_COMPILE_FLAGS]
    env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    use_fast_cpu_compiles(env)
    assert env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    env = {}
    use_fast_cpu_compiles(env)
    assert env["XLA_FLAGS"].split() == list(FAST_CPU_COMPILE_FLAGS)

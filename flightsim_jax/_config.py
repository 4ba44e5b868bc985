"""Float64 policy: the one place where the library turns on and checks double precision; and the XLA flags
under which its programs compile and run faster on CPU.

Importing :mod:`flightsim_jax` enables ``jax_enable_x64``. Every entry point that builds or runs a
simulation calls :func:`require_float64`, which fails loudly if double precision has been switched off
since (a float32 ECEF coordinate resolves to ~0.6 m, which is useless for trajectory work).

Importing it also adds :data:`FAST_CPU_COMPILE_FLAGS` to ``XLA_FLAGS`` (:func:`use_fast_cpu_compiles`), where
JAX has not started its backend yet and the variable does not set them otherwise.
"""

import os

import jax

jax.config.update("jax_enable_x64", True)


class Float64Error(RuntimeError):
    """Raised when JAX is not running in float64."""


def require_float64() -> None:
    """Raise :class:`Float64Error` unless ``jax_enable_x64`` is in effect."""
    if not jax.config.jax_enable_x64:
        raise Float64Error(
            "flightsim_jax needs float64: jax_enable_x64 is off. Call "
            "jax.config.update('jax_enable_x64', True) before building a simulation."
        )


FAST_CPU_COMPILE_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)
"""XLA flags under which the mission programs compile and run faster on CPU: XLA's older loop-fusion emitter
instead of its MLIR fusion emitters. Measured on the 2-core CPU (default, then with the flag):

- two test files, fresh caches (test_executive.py and test_gradients.py: 13 tests, 12 distinct flight programs):
  175 s (twice) against 130 s;
- the bundled mission without output grid, compile CPU seconds: the flight 20.3 / 16.5, a batch of 64 41.3 / 39.9,
  the reverse-mode gradient of |r_final| 199 / 181; run: the batch of 64 1294 / 798 ms, the gradient 297 / 216 ms,
  the flight 36.7 / 37.8 ms.

Results change in the last bits of the arithmetic, and adaptive step sequences with them. No effect on GPU."""


def use_fast_cpu_compiles(environ=os.environ) -> None:
    """Add :data:`FAST_CPU_COMPILE_FLAGS` to ``XLA_FLAGS`` in ``environ`` (this process's environment), each unless
    ``XLA_FLAGS`` already sets it (``--xla_cpu_use_fusion_emitters=true`` keeps XLA's default). XLA reads the
    variable once, when JAX starts its first backend, so this acts only before the first computation; importing
    :mod:`flightsim_jax` calls it (and starts no computation). Subprocesses inherit the variable."""
    flags = environ.get("XLA_FLAGS", "").split()
    given = {f.split("=")[0] for f in flags}
    environ["XLA_FLAGS"] = " ".join(flags + [f for f in FAST_CPU_COMPILE_FLAGS if f.split("=")[0] not in given])


use_fast_cpu_compiles()

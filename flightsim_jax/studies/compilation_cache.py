"""JAX's persistent compilation cache for studies and the study commands (DESIGN 7).

A study's programs (a Monte Carlo chunk, a targeting or optimisation Jacobian, a sensitivity or LinCov pass) take
from seconds to minutes to compile; with the persistent cache a second run of the same deck in a new process skips
XLA's part of that, and for the derivative programs the tracing too (they are kept exported in ``exported/`` of the
same directory: :mod:`flightsim_jax._export_cache`). JAX writes no cache entry for a program that holds a host
callback, and equinox's runtime checks inside diffrax are host callbacks on CPU unless ``EQX_ON_ERROR=nan``: study programs are
traced under :func:`cacheable`, where a failed check returns NaN (the executive reports a status; nothing raises
from inside a compiled flight).
"""

import contextlib
import os
from pathlib import Path

import jax

CACHE_ENV = "FLIGHTSIM_JAX_CACHE"
"""Environment variable naming the persistent compilation cache directory of studies (``off`` disables it)."""
DEFAULT_CACHE = Path.home() / ".cache" / "flightsim_jax" / "jax"
"""The cache directory when neither ``$FLIGHTSIM_JAX_CACHE`` nor JAX's own ``jax_compilation_cache_dir`` names one."""


@contextlib.contextmanager
def cacheable():
    """Trace with equinox's runtime checks as NaNs, not host callbacks (``EQX_ON_ERROR=nan``), so that the
    executable can enter the persistent cache; the previous setting is restored afterwards."""
    import equinox._errors as eqx_errors  # the module-level default that error_if reads when it is traced

    before = eqx_errors.EQX_ON_ERROR
    eqx_errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        eqx_errors.EQX_ON_ERROR = before


def enable_compilation_cache(path=None):
    """Turn on JAX's persistent compilation cache at ``path``; by default ``$FLIGHTSIM_JAX_CACHE``, else the directory
    JAX is already configured with (``jax_compilation_cache_dir``, ``$JAX_COMPILATION_CACHE_DIR``), else
    :data:`DEFAULT_CACHE`. ``"off"`` leaves the cache as it is. Returns the directory or None."""
    path = path or os.environ.get(CACHE_ENV) or jax.config.jax_compilation_cache_dir or str(DEFAULT_CACHE)
    if path == "off":
        return None
    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))  # JAX's defaults: programs that took >= 1 s to compile
    return str(path)

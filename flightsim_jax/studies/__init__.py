"""Studies: the master executive of DESIGN 7 (Monte Carlo, linear covariance, targeting, optimisation,
sensitivities), each a pure function of a compiled :class:`~flightsim_jax.executive.program.Program` whose
varied inputs are named by deck path and resolved once by :mod:`flightsim_jax.studies.paths`."""

from .paths import Resolution, deck_value, resolve, with_deck_value

__all__ = ["Resolution", "deck_value", "resolve", "with_deck_value"]

"""Analyses built on the executive: dispersions for Monte Carlo runs."""

from .dispersion import (
    POPULATION_3SIGMA as POPULATION_3SIGMA,
    PopulationFactors as PopulationFactors,
    disperse_population as disperse_population,
    disperse_rocket as disperse_rocket,
    population_factors as population_factors,
    run_dispersed_rockets as run_dispersed_rockets,
)

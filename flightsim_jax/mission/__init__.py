"""Mission input: the mission spec, TOML decks, the deck's [plane], and input processing (a spec -> a Program).
The event criteria, quantities and sequencing rules the executive applies live in :mod:`flightsim_jax.executive`."""

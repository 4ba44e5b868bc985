"""Studies: functions of a compiled Program driven by the same deck (DESIGN 7): Monte Carlo dispersions and
statistics."""

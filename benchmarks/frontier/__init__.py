"""The speed-accuracy frontier benchmark suite (issue 4): cases.py (the validation cases and their errors) and
sweep.py (configurations, sweep, Pareto fronts, convergence orders, outputs)."""

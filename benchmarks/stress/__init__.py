"""Stability stress grid: extreme time steps, impact Weber numbers, surface tension, viscosity, contact angles,
start configurations and long runs (see cases.py and run_stress.py)."""

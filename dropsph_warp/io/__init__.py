"""Input/output: USD point-instancer caches of particle simulations (writer and checks)."""

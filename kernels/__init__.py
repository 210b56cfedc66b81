"""Warp kernels of dropsph-warp, one module per concern.

Installed as ``dropsph_warp.kernels`` (see pyproject's package-dir). Kernels are launched over the
fluid particles ``[0, fluid_count)``; boundary (solid) particles follow the fluid in the same
position array, so a neighbour ``j >= fluid_count`` is a wall particle.
"""

"""The hash-grid neighbour list equals the all-pairs search (2D and 3D, random and lattice points)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from dropsph_warp.neighbors import NeighborList, brute_force_neighbors
from dropsph_warp.sampling import lattice_offsets


def _points(kind: str, dimension: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "random":
        p = rng.uniform(-0.01, 0.01, size=(1500, 3))
    else:
        p = lattice_offsets(0.01, 0.001, dimension) + rng.normal(0.0, 1e-5, size=(1, 3))
        p = p + rng.normal(0.0, 2e-5, size=p.shape)  # break exact ties at the cut-off distance
    if dimension == 2:
        p[:, 2] = 0.0
    return p


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("kind", ["random", "lattice"])
def test_neighbor_list_matches_brute_force(device, dimension, kind):
    rng = np.random.default_rng(7 + dimension)
    pts = _points(kind, dimension, rng)
    query = len(pts) // 2  # the first half are "fluid", all points are searched
    radius = 0.0025
    nl = NeighborList(radius, dimension, device)
    x = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device)
    nl.build(x, query)
    got = nl.as_sets()
    want = brute_force_neighbors(pts, query, radius)
    assert sum(len(s) for s in want) > 10 * query  # the test has real neighbourhoods
    mismatched = [i for i in range(query) if got[i] != want[i]]
    assert not mismatched, f"{len(mismatched)} lists differ, e.g. particle {mismatched[0]}"
    assert nl.total == sum(len(s) for s in want)


def test_neighbor_list_rebuild_after_motion(device):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.005, 0.005, size=(800, 3))
    nl = NeighborList(0.0015, 3, device)
    for shift in (0.0, 0.02):
        moved = pts + shift * rng.uniform(-1, 1, size=pts.shape)
        nl.build(wp.array(moved.astype(np.float32), dtype=wp.vec3, device=device), len(moved))
        assert nl.as_sets() == brute_force_neighbors(moved, len(moved), 0.0015)

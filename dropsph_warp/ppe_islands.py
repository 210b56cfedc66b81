"""Where a Dirichlet-surface PPE is singular: interior rows that no free-surface value reaches.

With ``numerics.free_surface_condition = "dirichlet"`` the PPE's unknowns are the interior (non-surface) fluid
particles; a pair i, j closer than the support h couples them with a_ij > 0 (kernels/pressure.py), and a surface
neighbour j enters row i's diagonal with its known pressure on the right-hand side. Wall neighbours add nothing to
the matrix (their mirrored pressure goes to the right-hand side). So each connected set of interior particles
(linked through interior-interior pairs) is a graph Laplacian block that is positive definite if and only if one of
its particles has a surface neighbour; a set with none (an *island*) is singular, and an interior particle with no
fluid neighbour at all is a zero row. CG cannot converge on such a system unless its right-hand side happens to be
consistent.

This module finds those sets on the host from positions and surface flags (numpy and scipy; a diagnostic, not a
step kernel): :func:`find_ppe_islands`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PpeIslands:
    """Interior particle sets of a Dirichlet PPE without a surface neighbour.

    ``labels``: component id of every interior particle (-1 for surface particles), over the fluid particles;
    ``island_ids``: the component ids that no surface value reaches; ``sizes``: particles in each of them;
    ``isolated``: interior fluid particles with no fluid neighbour inside the support (zero rows);
    ``interior``: how many rows are unknowns; ``components``: how many connected interior sets there are."""

    labels: np.ndarray
    island_ids: np.ndarray
    sizes: np.ndarray
    isolated: np.ndarray
    interior: int
    components: int

    @property
    def mask(self) -> np.ndarray:
        """(N,) bool over the fluid particles: the rows of every island."""
        return np.isin(self.labels, self.island_ids) & (self.labels >= 0)

    @property
    def count(self) -> int:
        return int(len(self.island_ids))


def find_ppe_islands(fluid_x: np.ndarray, free_surface: np.ndarray, support: float) -> PpeIslands:
    """The islands of the PPE of ``fluid_x`` [m] (N, 2 or 3) with surface flags ``free_surface`` (N,) and kernel
    support ``support`` [m] (pairs closer than this couple). Raises ValueError on mismatched shapes or a support
    that is not > 0."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    x = np.asarray(fluid_x, dtype=np.float64)
    fs = np.asarray(free_surface) != 0
    if x.ndim != 2 or len(x) != len(fs):
        raise ValueError(f"fluid_x {x.shape} and free_surface {fs.shape} must be (N, d) and (N,)")
    if not support > 0.0:
        raise ValueError(f"support must be > 0 m (got {support!r})")
    n = len(x)
    pairs = cKDTree(x).query_pairs(support, output_type="ndarray")
    i, j = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, int), np.zeros(0, int))
    interior = ~fs
    has_fluid_neighbour = np.zeros(n, dtype=bool)
    has_fluid_neighbour[i] = True
    has_fluid_neighbour[j] = True
    both = interior[i] & interior[j]
    graph = coo_matrix((np.ones(int(both.sum())), (i[both], j[both])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels = np.where(interior, comp, -1)
    # a component is anchored when one of its rows has a surface neighbour
    anchored_pair = interior[i] & fs[j]
    anchored_pair_rev = interior[j] & fs[i]
    anchored = np.unique(np.concatenate([comp[i[anchored_pair]], comp[j[anchored_pair_rev]]]))
    interior_comps = np.unique(comp[interior])
    islands = np.setdiff1d(interior_comps, anchored)
    sizes = np.bincount(comp[interior], minlength=int(comp.max()) + 1 if n else 0)[islands].astype(np.int64)
    return PpeIslands(
        labels=labels,
        island_ids=islands,
        sizes=sizes,
        isolated=np.nonzero(interior & ~has_fluid_neighbour)[0],
        interior=int(interior.sum()),
        components=int(len(interior_comps)),
    )

"""Topology of triangle and edge lists: connected components and boundary loops."""

from __future__ import annotations

import numpy as np

from ..errors import MeshingError

__all__ = ["vertex_components", "edge_loops"]


def vertex_components(n: int, edges: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Connected-component id of every vertex in ``mask`` over ``edges`` (-1 elsewhere)."""
    # scipy is imported here, not with the module: the volume mesher's fresh process imports
    # this module and compiles from source every module imported after numpy and gmsh (see
    # cimodel.volume.mesher._fill_isolated); scipy.sparse there cost 0.9 s per mesh.
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = mask[edges[:, 0]] & mask[edges[:, 1]]
    e = edges[keep]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp = comp.astype(np.int64)
    comp[~mask] = -1
    return comp


def edge_loops(edges: np.ndarray) -> list[np.ndarray]:
    """Split boundary edges ``(e, 2)`` into closed vertex loops; raise if they do not close."""
    nbrs: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nbrs.setdefault(a, []).append(b)
        nbrs.setdefault(b, []).append(a)
    bad = [v for v, nb in nbrs.items() if len(nb) != 2]
    if bad:
        raise MeshingError(
            f"boundary loop: expected every boundary vertex to have 2 boundary edges, "
            f"{len(bad)} vertices have not (the cut or the round-window region is not a "
            f"simple closed curve)"
        )
    loops = []
    seen: set[int] = set()
    for start in sorted(nbrs):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        prev, cur = start, nbrs[start][0]
        while cur != start:
            loop.append(cur)
            seen.add(cur)
            a, b = nbrs[cur]
            prev, cur = cur, (b if a == prev else a)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops

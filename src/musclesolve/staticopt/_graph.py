"""Small graph helpers in numpy (the batched solver's and the bounds' block structure).

:func:`connected_components` replaces ``scipy.sparse.csgraph.connected_components`` on the small
dense patterns the solvers split into independent blocks (tens of nodes), so a static
optimisation does not import SciPy (about 0.2 s of a command-line run).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["connected_components"]


def connected_components(adj: npt.ArrayLike) -> tuple[int, npt.NDArray[np.int32]]:
    """The connected components of the undirected graph of a square boolean adjacency matrix.

    An edge i–j exists where ``adj[i, j]`` or ``adj[j, i]`` is nonzero. Components are numbered
    in the order of their smallest node (as ``scipy.sparse.csgraph.connected_components`` with
    ``directed=False`` numbers them).

    Returns
    -------
    (n_components, labels), labels (n,) the component of each node.
    """
    a = np.asarray(adj) != 0
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"connected_components: adjacency must be square, got shape {a.shape}")
    a = a | a.T
    n = a.shape[0]
    label = np.full(n, -1, dtype=np.int32)
    n_comp = 0
    for start in range(n):
        if label[start] >= 0:
            continue
        member = np.zeros(n, dtype=bool)
        member[start] = True
        front = member
        while front.any():  # breadth-first: the nodes next to the front, not yet reached
            front = a[front].any(axis=0) & ~member
            member |= front
        label[member] = n_comp
        n_comp += 1
    return n_comp, label

"""Where a node's displacement lives in the displacement vector.

The displacement space is a blocked 2-D vector space (``_compat.vector_function_space``): the
local dof array holds (x, y) of local node 0, then of node 1, and so on. Contact, cavities, the
plates' held rows and the compiled force's gathers all address node values through this layout.
"""
from __future__ import annotations

import numpy as np

#: Displacement components per node (plane strain: x = T, y = R).
DIM = 2


def node_dofs(nodes: np.ndarray) -> np.ndarray:
    """The local dofs of ``nodes`` (local node indices, any shape), x then y of each node in turn.

    A 1-D array of n nodes gives the 2n dofs in node order; an (m, k) array gives (m, 2k) — the
    dofs of each row's nodes, e.g. the element dofs of a cell → node table.
    """
    nodes = np.asarray(nodes, dtype=np.int64)
    dofs = nodes[..., None] * DIM + np.arange(DIM)
    return dofs.reshape(*nodes.shape[:-1], -1) if nodes.ndim else dofs

"""node_dofs against the layout dolfinx gives the displacement space: interpolating x ↦ (x, y)
puts each node's own coordinates at the dofs node_dofs names for it."""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat
from dolfdens.model.dofs import node_dofs


def test_node_dofs_address_each_nodes_components():
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 3, 2)
    V = _compat.vector_function_space(mesh)
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: np.vstack([x[0] + 10.0, x[1] - 10.0]))
    coordinates = V.tabulate_dof_coordinates()[:, :2]  # one row per node of the blocked space
    nodes = np.arange(len(coordinates))[::-1]
    values = u.x.array[node_dofs(nodes)].reshape(-1, 2)
    np.testing.assert_allclose(values, coordinates[nodes] + [10.0, -10.0], atol=1e-12)
    # a table of nodes (e.g. cell → nodes) gives each row's dofs in order
    table = np.array([[2, 0, 1], [4, 3, 5]])
    np.testing.assert_array_equal(node_dofs(table), [[4, 5, 0, 1, 2, 3], [8, 9, 6, 7, 10, 11]])
    assert node_dofs(np.array([], dtype=np.int32)).shape == (0,)

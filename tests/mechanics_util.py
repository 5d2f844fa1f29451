"""Small meshes and boundary-dof helpers shared by the mechanics tests."""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat, units
from dolfdens.model import materials

#: Cell-wall-like isotropic test material: E = 10 GPa, ν = 0.3 (MPa), 1500 kg/m³.
E_TEST = 1.0e4
NU_TEST = 0.3
RHO_TEST = units.density_to_internal(1500.0)


def rectangle(comm: MPI.Comm, length: float, height: float, nx: int, ny: int, diagonal="right"):
    """[0, length] × [0, height] (µm) in 2·nx·ny triangles (P1 geometry)."""
    kind = {"right": dolfinx.mesh.DiagonalType.right, "crossed": dolfinx.mesh.DiagonalType.crossed}[diagonal]
    return dolfinx.mesh.create_rectangle(comm, [np.array([0.0, 0.0]), np.array([length, height])], [nx, ny],
                                         dolfinx.mesh.CellType.triangle, diagonal=kind)


def curved_square(comm: MPI.Comm, size: float = 10.0, h: float = 2.5):
    """A square with a circular hole meshed by gmsh in 6-node triangles (P2 geometry)."""
    model = None
    session = None
    if comm.rank == 0:
        session = _compat.gmsh_session()
        gmsh = session.__enter__()
        gmsh.model.add("curved")
        square = gmsh.model.occ.addRectangle(0, 0, 0, size, size)
        hole = gmsh.model.occ.addDisk(size / 2, size / 2, 0, size / 5, size / 5)
        gmsh.model.occ.cut([(2, square)], [(2, hole)])
        gmsh.model.occ.synchronize()
        surfaces = [tag for _, tag in gmsh.model.getEntities(2)]
        gmsh.model.addPhysicalGroup(2, surfaces, 1)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMax", h)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.setOrder(2)
        model = gmsh.model
    mesh, cell_tags, _ = _compat.model_to_mesh(model, comm, 0, gdim=2)
    if session is not None:
        session.__exit__(None, None, None)
    return mesh


def component_dofs(V, component: int, marker) -> np.ndarray:
    """Local dof indices (into the flat u.x.array) of one component on boundary facets where ``marker``."""
    mesh = V.mesh
    mesh.topology.create_connectivity(1, 2)
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 1, marker)
    Vc, _ = V.sub(component).collapse()
    return np.asarray(dolfinx.fem.locate_dofs_topological((V.sub(component), Vc), 1, facets)[0], dtype=np.int32)


def owned_dof_count(V) -> int:
    return V.dofmap.index_map.size_local * V.dofmap.index_map_bs


def interpolate_vector(V, function) -> dolfinx.fem.Function:
    u = dolfinx.fem.Function(V)
    u.interpolate(function)
    return u


def isotropic_stiffness():
    return materials.isotropic_plane_strain(E_TEST, NU_TEST)


def orthotropic_wall_stiffness():
    """A cell-wall-like orthotropic plane-strain stiffness in wall axes (MPa): stiff along the wall."""
    return np.array([[12000.0, 2500.0, 0.0], [2500.0, 5000.0, 0.0], [0.0, 0.0, 1500.0]])

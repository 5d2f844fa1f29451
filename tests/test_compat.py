"""The compatibility layer on the installed dolfinx (0.5.2 on Debian 12, 0.9 on Debian 13).

Each check is a property that must hold on both versions: shapes, shared memory, tags that
survive a gmsh → dolfinx → XDMF round trip, areas that are known exactly.
"""
from __future__ import annotations

import pathlib

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat


def two_triangle_square(comm: MPI.Comm, degree: int = 2) -> dolfinx.mesh.Mesh:
    """The unit square as two P1 or P2 triangles, built by hand (DOLFINx node order)."""
    if comm.rank == 0:
        if degree == 1:
            x = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
            cells = np.array([[0, 1, 2], [0, 2, 3]])
        else:
            # vertices 0-3, then mid-edge nodes; P2 triangle order: v0 v1 v2 e(1,2) e(0,2) e(0,1)
            x = np.array([[0, 0], [1, 0], [1, 1], [0, 1],
                          [1, .5], [.5, .5], [.5, 0], [.5, 1], [0, .5]], dtype=float)
            cells = np.array([[0, 1, 2, 4, 5, 6], [0, 2, 3, 7, 8, 5]])
    else:
        x = np.zeros((0, 2))
        cells = np.zeros((0, 3 if degree == 1 else 6), dtype=np.int64)
    return _compat.create_mesh(comm, cells, x, degree=degree)


def area(mesh, tags=None, value=None) -> float:
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=tags)
    integrand = dolfinx.fem.Constant(mesh, _compat.ScalarType(1.0))
    measure = dx if value is None else dx(value)
    local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand * measure))
    return mesh.comm.allreduce(local, op=MPI.SUM)


def test_version_is_known():
    assert len(_compat.DOLFINX_VERSION) >= 2
    assert _compat.DOLFINX_VERSION >= (0, 5)


@pytest.mark.parametrize("degree", [1, 2])
def test_create_mesh_and_geometry_dofmap(degree):
    mesh = two_triangle_square(MPI.COMM_SELF, degree)
    dofmap = _compat.geometry_dofmap(mesh)
    assert dofmap.shape == (2, 3 if degree == 1 else 6)
    assert area(mesh) == pytest.approx(1.0, rel=1e-14)


def test_function_spaces_of_each_shape():
    mesh = two_triangle_square(MPI.COMM_SELF)
    scalar = _compat.function_space(mesh, "Lagrange", 2)
    vector = _compat.vector_function_space(mesh)
    tensor = _compat.function_space(mesh, "DG", 0, (2, 2))
    assert scalar.dofmap.index_map_bs == 1
    assert vector.dofmap.index_map_bs == 2
    assert tensor.dofmap.index_map_bs == 4
    # 9 P2 nodes on the two-triangle square, 2 components each
    assert vector.dofmap.index_map.size_global == 9
    assert _compat.dofmap_array(vector).shape == (2, 6)
    assert _compat.interpolation_points(vector).shape == (6, 2)


def test_petsc_vec_shares_memory_with_the_array():
    mesh = two_triangle_square(MPI.COMM_SELF)
    u = dolfinx.fem.Function(_compat.vector_function_space(mesh))
    vec = _compat.petsc_vec(u)
    vec.set(3.0)
    assert np.all(u.x.array == 3.0)
    u.x.array[:] = 2.0
    assert vec.sum() == pytest.approx(2.0 * u.x.array.size)


def test_a_borrowed_petsc_vec_works_in_its_block_and_leaves_the_array_and_the_function_usable():
    """The wrapper of one use is the array's (writes show in it); after the block the Function and
    its array work on (0.5: that wrapper was destroyed, a new one comes at the next access)."""
    mesh = two_triangle_square(MPI.COMM_SELF)
    u = dolfinx.fem.Function(_compat.vector_function_space(mesh))
    with _compat.borrowed_petsc_vec(u) as vec:
        vec.set(3.0)
    assert np.all(u.x.array == 3.0)
    u.x.array[:] = 2.0
    with _compat.borrowed_petsc_vec(u) as vec:
        assert vec.sum() == pytest.approx(2.0 * u.x.array.size)
    assert _compat.petsc_vec(u).sum() == pytest.approx(2.0 * u.x.array.size)


def test_meshtags_sorts_and_selects():
    mesh = two_triangle_square(MPI.COMM_SELF)
    tags = _compat.meshtags(mesh, 2, [1, 0], [7, 5], name="cells")
    assert list(tags.indices) == [0, 1] and list(tags.values) == [5, 7]
    assert list(_compat.tag_indices(tags, 7)) == [1]
    assert tags.name == "cells"
    assert area(mesh, tags, 7) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="twice"):
        _compat.meshtags(mesh, 2, [0, 0], [1, 2])


def gmsh_square_with_hole(gmsh, hole: bool = True):
    """A 2 x 1 rectangle split into two tagged halves, second order, with tagged outer boundary."""
    gmsh.model.add("compat-test")
    left = gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
    right = gmsh.model.occ.addRectangle(1, 0, 0, 1, 1)
    gmsh.model.occ.fragment([(2, left)], [(2, right)])
    gmsh.model.occ.synchronize()
    surfaces = sorted(tag for _, tag in gmsh.model.getEntities(2))
    gmsh.model.addPhysicalGroup(2, [surfaces[0]], 1)
    gmsh.model.addPhysicalGroup(2, [surfaces[1]], 2)
    boundary = [abs(tag) for _, tag in gmsh.model.getBoundary([(2, s) for s in surfaces], oriented=False)]
    gmsh.model.addPhysicalGroup(1, boundary, 10)
    gmsh.option.setNumber("Mesh.CharacteristicLengthMax", 0.25)
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(2)


def test_gmsh_model_to_mesh_msh_and_xdmf_round_trip(tmp_path):
    comm = MPI.COMM_SELF
    with _compat.gmsh_session() as gmsh:
        with _compat.gmsh_session():  # re-entrant
            gmsh_square_with_hole(gmsh)
        mesh, cell_tags, facet_tags = _compat.model_to_mesh(gmsh.model, comm, 0, gdim=2)
        gmsh.write(str(tmp_path / "m.msh"))
        gmsh.model.remove()
    assert _compat.geometry_dofmap(mesh).shape[1] == 6  # 6-node triangles survive
    assert area(mesh, cell_tags, 1) == pytest.approx(1.0, rel=1e-12)
    assert area(mesh, cell_tags, 2) == pytest.approx(1.0, rel=1e-12)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    perimeter = dolfinx.fem.assemble_scalar(dolfinx.fem.form(dolfinx.fem.Constant(mesh, 1.0) * ds(10)))
    assert perimeter == pytest.approx(6.0, rel=1e-12)

    mesh2, cell_tags2, facet_tags2 = _compat.read_msh(tmp_path / "m.msh", comm)
    assert area(mesh2, cell_tags2, 2) == pytest.approx(1.0, rel=1e-12)
    assert len(facet_tags2.indices) == len(facet_tags.indices)

    _compat.write_mesh_xdmf(tmp_path / "m.xdmf", mesh, cell_tags, facet_tags)
    mesh3, cell_tags3, facet_tags3 = _compat.read_mesh_xdmf(tmp_path / "m.xdmf", comm)
    assert area(mesh3, cell_tags3, 1) == pytest.approx(1.0, rel=1e-12)
    assert sorted(set(facet_tags3.values)) == [10]
    assert len(facet_tags3.indices) == len(facet_tags.indices)


def test_read_msh_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.msh"):
        _compat.read_msh(tmp_path / "nope.msh", MPI.COMM_SELF)


def test_colliding_cells_and_original_index():
    mesh = two_triangle_square(MPI.COMM_SELF, 1)
    cells = _compat.colliding_cells(mesh, np.array([[0.9, 0.1, 0.0], [0.1, 0.9, 0.0], [2.0, 2.0, 0.0]]))
    original = _compat.original_cell_index(mesh)
    assert cells[2] == -1
    # (0.9, 0.1) is in the first input triangle, (0.1, 0.9) in the second
    assert original[cells[0]] == 0 and original[cells[1]] == 1


@pytest.mark.mpi(min_size=2)
def test_scatter_reverse_add_sums_ghosts_into_owners():
    comm = MPI.COMM_WORLD
    mesh = dolfinx.mesh.create_unit_square(comm, 6, 6)
    V = _compat.function_space(mesh, "Lagrange", 1)
    u = dolfinx.fem.Function(V)
    u.x.array[:] = 1.0  # every rank adds 1 for each copy (owned or ghost) it holds
    _compat.scatter_reverse_add(u.x)
    n_owned = V.dofmap.index_map.size_local
    total = comm.allreduce(u.x.array[:n_owned].sum(), op=MPI.SUM)
    copies = comm.allreduce(u.x.array.size, op=MPI.SUM)
    assert total == pytest.approx(copies)
    assert comm.allreduce(V.dofmap.index_map.num_ghosts, op=MPI.SUM) > 0


@pytest.mark.mpi(min_size=2)
def test_gmsh_mesh_distributes_with_tags():
    comm = MPI.COMM_WORLD
    model = None
    if comm.rank == 0:
        session = _compat.gmsh_session()
        gmsh = session.__enter__()
        gmsh_square_with_hole(gmsh)
        model = gmsh.model
    mesh, cell_tags, _ = _compat.model_to_mesh(model, comm, 0, gdim=2)
    if comm.rank == 0:
        session.__exit__(None, None, None)
    assert area(mesh, cell_tags, 1) == pytest.approx(1.0, rel=1e-12)
    assert comm.allreduce(mesh.topology.index_map(2).size_local, op=MPI.SUM) > 0


def test_jit_sources_an_interrupted_compile_left_are_removed_and_nothing_else(tmp_path):
    """FFCx claims a module with its .c and marks it compiled with .c.cached: a claim without the
    mark older than the limit is a leftover (removed); a compiled module, or a claim younger than
    the limit (a compile in progress elsewhere), is kept."""
    import os
    import time

    def source(name: str, age_s: float, compiled: bool) -> pathlib.Path:
        path = tmp_path / f"libffcx_forms_{name}.c"
        path.write_text("/* generated */")
        os.utime(path, (time.time() - age_s,) * 2)
        if compiled:
            path.with_suffix(".c.cached").touch()
        return path

    abandoned = source("abandoned", 3600.0, compiled=False)
    compiled = source("compiled", 3600.0, compiled=True)
    in_progress = source("in_progress", 5.0, compiled=False)
    assert _compat.remove_abandoned_jit_sources(300.0, cache_dir=tmp_path) == [abandoned]
    assert not abandoned.exists() and compiled.exists() and in_progress.exists()
    assert _compat.remove_abandoned_jit_sources(300.0, cache_dir=tmp_path / "missing") == []


def test_the_jit_cache_dir_is_where_forms_are_compiled():
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_SELF, 1, 1)
    dolfinx.fem.assemble_scalar(dolfinx.fem.form(dolfinx.fem.Constant(mesh, 2.5) * ufl.dx(domain=mesh)))
    assert any(_compat.jit_cache_dir().glob("libffcx_forms_*.c.cached"))


def test_a_new_process_clears_the_abandoned_claims_before_it_compiles(tmp_path):
    """Importing the compatibility module (which every module that builds forms does) removes an
    abandoned claim from the real JIT cache, so a killed compile cannot fail the next run."""
    import os
    import subprocess
    import sys
    import time

    claim = _compat.jit_cache_dir() / "libffcx_forms_dolfdens_test_abandoned_claim.c"
    claim.write_text("/* generated */")
    os.utime(claim, (time.time() - 3600.0,) * 2)
    result = subprocess.run([sys.executable, "-c", "import dolfdens._compat"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert not claim.exists()
    assert "interrupted compile" in result.stderr

"""Geometry of a section on its (distributed) mesh: extent, boundary measures, enclosed area, outline facets."""
from __future__ import annotations

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.mesh
from dolfdens import _compat
from dolfdens.model import materials


def mesh_extent(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (x, y) of the bounding box of a distributed mesh (µm), on every rank."""
    x = mesh.geometry.x[:, :2]
    low, high = np.empty(2), np.empty(2)
    mesh.comm.Allreduce(x.min(axis=0) if len(x) else np.full(2, np.inf), low, op=MPI.MIN)
    mesh.comm.Allreduce(x.max(axis=0) if len(x) else np.full(2, -np.inf), high, op=MPI.MAX)
    return low, high


def boundary_measure(mesh, facets: np.ndarray, model: materials.MaterialModel):
    """``ds`` restricted to the local ``facets``, with the quadrature of ``model`` (at least degree 3)."""
    tags = _compat.meshtags(mesh, mesh.topology.dim - 1, facets, 1)
    return ufl.Measure("ds", domain=mesh, subdomain_data=tags,
                       metadata={"quadrature_degree": max(model.quadrature_degree, 3)})(1)


def integrate(mesh, integrand) -> float:
    """The integral of a UFL form of rank 0 over the whole (distributed) mesh, on every rank."""
    return mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand)), op=MPI.SUM)


def enclosed_area(mesh, facets: np.ndarray) -> float:
    """½ ∮ x · n ds over ``facets`` (µm²): the area enclosed by a closed boundary, holes subtracted.

    n is the outward normal of the mesh, so the facets of an inner hole count negatively.
    """
    x = ufl.SpatialCoordinate(mesh)
    ds = boundary_measure(mesh, facets, materials.MaterialModel())
    return 0.5 * integrate(mesh, ufl.dot(x, ufl.FacetNormal(mesh)) * ds)


def outline_facets(tissue) -> np.ndarray:
    """Local facets of a tissue mesh's outer outline(s): tag-1 facets that do not lie on a masked hole.

    The mesher tags outlines and holes alike as outer boundary (docs/theory.md §3); a hole is an internal
    free surface like a lumen, so the homogenisation loads the outlines only. A facet belongs to
    the curve (outline or hole polygon of the geometry) whose points lie nearest its midpoint.
    """
    from scipy.spatial import cKDTree

    from dolfdens.meshing import tags as tagging

    mesh = tissue.mesh
    facets = _compat.tag_indices(tissue.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    holes = tissue.geometry.holes
    if not holes or not len(facets):
        return facets
    midpoints = dolfinx.mesh.compute_midpoints(mesh, mesh.topology.dim - 1, facets)[:, :2]
    to_outline = cKDTree(np.vstack(tissue.geometry.outlines)).query(midpoints)[0]
    to_hole = cKDTree(np.vstack(holes)).query(midpoints)[0]
    return facets[to_outline <= to_hole]

"""Meshing of tissue geometry (docs/theory.md §3): gmsh 6-node triangles with cell and facet tags."""

"""Meshing of tissue geometry (SPEC §3): gmsh 6-node triangles with cell and facet tags."""

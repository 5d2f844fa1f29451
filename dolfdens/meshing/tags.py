"""Tag numbers of tissue meshes, shared by the mesher, the materials, contact and cavities.

Cell tags (dimension 2)
    ``CML_TAG`` for the compound middle lamella; ``tracheid_tag(i)`` = 1000 + i for the wall of
    tracheid ``i`` (ids start at 1).
    ``FRAME_TAG`` for the embedding frame a windowed homogenisation meshes around a section.
Facet tags (dimension 1)
    ``OUTER_BOUNDARY_TAG`` for the outer boundary of the section; ``tracheid_tag(i)`` for the lumen
    surface of tracheid ``i`` (each lumen is a contact surface and a fluid cavity);
    ``FRAME_BOUNDARY_TAG`` for the outer boundary of an embedding frame.

gmsh physical groups use the same numbers (they are per dimension, so the lumen of tracheid ``i``
and its wall share a number).
"""
from __future__ import annotations

import numpy as np

CML_TAG = 1
OUTER_BOUNDARY_TAG = 1
FRAME_TAG = 2
FRAME_BOUNDARY_TAG = 2
TRACHEID_TAG_OFFSET = 1000


def tracheid_tag(tracheid_id):
    """Cell tag of tracheid ``tracheid_id``'s wall, and facet tag of its lumen (works on arrays)."""
    return TRACHEID_TAG_OFFSET + np.asarray(tracheid_id) if np.ndim(tracheid_id) else TRACHEID_TAG_OFFSET + int(tracheid_id)


def tracheid_id(tag):
    """Inverse of :func:`tracheid_tag`; 0 for the CML / outer boundary (works on arrays)."""
    tag = np.asarray(tag)
    ids = np.where(tag >= TRACHEID_TAG_OFFSET, tag - TRACHEID_TAG_OFFSET, 0)
    return ids if ids.ndim else int(ids)


def is_tracheid_tag(tag) -> np.ndarray | bool:
    return np.asarray(tag) >= TRACHEID_TAG_OFFSET

"""Homogenisation of a tissue mesh: the wall and CML stiffness at a moisture and lignin factor, loaded on its outlines."""
from __future__ import annotations

from dolfdens import _compat, units
from dolfdens.errors import InputError
from dolfdens.homogenization.homogenizer import SectionHomogenizer
from dolfdens.homogenization.results import EffectiveStiffness
from dolfdens.homogenization.section import outline_facets


def tissue_homogenizer(tissue, moisture: float, red: float, params=None, **options) -> SectionHomogenizer:
    """A :class:`SectionHomogenizer` for a :class:`~dolfdens.meshing.load.TissueMesh` at ω and ``red``.

    ``moisture`` ω is a mass fraction (0–0.30), ``red`` the lignin factor (0 < red ≤ 1); walls get
    the micromechanics stiffness of their own thickness rotated by the wall orientation, the CML
    its isotropic stiffness (:func:`dolfdens.model.tissue.tissue_stiffness`). The strain is imposed
    on the outlines; masked holes stay free and are left out of the section area.
    """
    from dolfdens.meshing import tags as tagging
    from dolfdens.model.tissue import tissue_stiffness

    units.check_moisture(moisture)
    units.check_red(red)
    stiffness = tissue_stiffness(tissue, moisture, red, params)
    all_outer = _compat.tag_indices(tissue.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    if options.get("boundary") == "minimal" and len(tissue.geometry.outlines) > 1:
        raise InputError(f"{tissue.path}: the section has {len(tissue.geometry.outlines)} separate outlines; "
                         "the minimal-kinematic condition needs one connected section (use 'affine')")
    if options.get("boundary") == "periodic" and "period" not in options:
        periodic = tissue.geometry.provenance.get("periodic")
        if not periodic:
            raise InputError(f"{tissue.path}: not a periodic tile (grow one with dolfdens grow --periodic); "
                             "use the 'affine' or 'minimal' boundary condition")
        options = dict(options, period=tuple(periodic["period_um"]))
    return SectionHomogenizer(stiffness, outline_facets(tissue), all_outer, **options)


#: ``boundary`` values of :func:`homogenize_tissue`: Hill's two bounds, and the estimates between them.
TISSUE_BOUNDARY_CONDITIONS = ("estimate", "affine", "minimal", "periodic", "window")


def is_periodic_tile(tissue) -> bool:
    """Whether a tissue mesh is a periodic tile (grown with ``dolfdens grow --periodic``)."""
    return bool(tissue.geometry.provenance.get("periodic"))


def estimate_boundary(tissue) -> str:
    """The estimate between the bounds for a tissue: ``"periodic"`` on a periodic tile, ``"window"``
    (the window method, :mod:`dolfdens.homogenization.window`) on any other section."""
    return "periodic" if is_periodic_tile(tissue) else "window"


def homogenize_tissue(tissue, moisture: float, red: float, params=None, **options) -> EffectiveStiffness:
    """Effective stiffness (MPa) of a tissue mesh at moisture ω (mass fraction) and lignin factor ``red``.

    ``boundary`` (default ``"affine"``) is one of :data:`TISSUE_BOUNDARY_CONDITIONS`:
    ``"estimate"`` takes :func:`estimate_boundary`; ``"window"`` meshes the section again inside a
    frame (:func:`~dolfdens.homogenization.window.frame_tissue`) and takes the window method's
    estimate, linear law only; the others are :class:`SectionHomogenizer`'s.
    """
    boundary = options.get("boundary", "affine")
    if boundary not in TISSUE_BOUNDARY_CONDITIONS:
        raise InputError(f"boundary condition {boundary!r}: choose one of {', '.join(TISSUE_BOUNDARY_CONDITIONS)}")
    if boundary == "estimate":
        boundary = estimate_boundary(tissue)
        options = dict(options, boundary=boundary)
    if boundary == "window":
        from dolfdens.homogenization.window import frame_tissue, window_estimate

        check_window_options(options)
        units.check_moisture(moisture)
        units.check_red(red)
        return window_estimate(frame_tissue(tissue, moisture, red, params), linear=options.get("linear"),
                               area_basis=options.get("area_basis", "section"))
    return tissue_homogenizer(tissue, moisture, red, params, **options).compute()


def check_window_options(options: dict) -> None:
    """Refuse options the window estimate cannot honour (it is linear)."""
    model = options.get("model")
    if model is not None and getattr(model, "law", "linear") != "linear":
        raise InputError(f"the window estimate is linear (small strain); got the {model.law!r} law — "
                         "use the affine or minimal bound for a secant stiffness")

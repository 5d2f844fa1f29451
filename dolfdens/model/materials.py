"""Orthotropic plane-strain cell-wall material in UFL (SPEC §4).

The constitutive law is Saint Venant–Kirchhoff in the element's material axes,
``S = C : E`` with ``E = ½(FᵀF − I)`` the Green–Lagrange strain, written in 2-D Voigt notation
``[E11, E22, 2 E12]`` (engineering shear) with a per-cell stiffness ``C`` (3 × 3, MPa) that is
already rotated into tissue axes (x = T, y = R): the micromechanics gives each tracheid its wall
stiffness and each element its wall orientation (SPEC §2). The first Piola stress ``P = F S``
drives the internal force ``∫ P : ∇w dX``.

Robustness against inversion
----------------------------
SVK softens without bound in compression (its energy vanishes as J → 0) and lets an element
turn inside out under heavy compaction. dolfdens adds a volumetric barrier that is *identically
zero* for J ≥ J₀ and grows without bound as J → 0::

    W_barrier(J) = ½ κ (ln(J / J₀))²   for J < J₀,   0 otherwise,

with κ the element's plane-strain bulk modulus ``(C11 + C22 + 2 C12) / 4`` times a factor
(default 3) and J₀ = 0.7 by default. The barrier is C¹ at J₀ (value and slope zero), so for every
state with J ≥ J₀ — the whole small-strain range and most of a densification — the response is
exactly SVK, whose linearisation is exactly the linear orthotropic law. Its stress is
``P_barrier = κ ln(J/J₀) F⁻ᵀ`` (J < J₀).

Why J₀ = 0.7: in uniaxial compression SVK's stress peaks at the stretch λ = 1/√3 ≈ 0.58 and then
falls, so without help a compressed fold hinge localises and inverts. The barrier must take over
before that stretch is reached, also when the material expands sideways (then J > λ); with
J₀ = 0.7 the tangent stays positive down to J → 0 (checked in the ring-crush test, where the
fold tips reach J ≈ 0.4). Cell-wall substance does not lose 30 % of its volume elastically anyway.

Units: stiffness MPa, stress MPa, strain energy density MPa = pJ/µm³.
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import ufl

if TYPE_CHECKING:
    import dolfinx.fem

#: Default quadrature degree: 3 points per triangle, as ABAQUS CPE6M.
DEFAULT_QUADRATURE_DEGREE = 2


@dataclasses.dataclass(frozen=True)
class MaterialModel:
    """Choices of the constitutive law (not the data: that is the stiffness field).

    Parameters
    ----------
    kind
        ``"svk"`` (geometrically non-linear, default) or ``"linear"`` (small strain, for comparison
        and benchmarks).
    barrier_j0
        J₀ of the inversion barrier (0 < J₀ < 1); ``None`` switches the barrier off.
    barrier_factor
        κ as a multiple of the element's plane-strain bulk modulus.
    quadrature_degree
        Quadrature degree of the internal-force form (2 = 3 points per triangle).
    barrier_quadrature_degree
        Quadrature degree of the inversion barrier's term (4 = 6 points, near vertices and edges).
    """

    kind: str = "svk"
    barrier_j0: float | None = 0.7
    barrier_factor: float = 3.0
    quadrature_degree: int = DEFAULT_QUADRATURE_DEGREE
    barrier_quadrature_degree: int = 4

    def __post_init__(self):
        from dolfdens.errors import InputError

        if self.kind not in ("svk", "linear"):
            raise InputError(f"material kind {self.kind!r} is not known; use 'svk' or 'linear'")
        if self.barrier_j0 is not None and not 0.0 < self.barrier_j0 < 1.0:
            raise InputError(f"barrier_j0 = {self.barrier_j0!r} must lie in (0, 1) (or be None)")
        if self.barrier_factor < 0:
            raise InputError(f"barrier_factor = {self.barrier_factor!r} must be ≥ 0")
        if self.quadrature_degree < 1:
            raise InputError(f"quadrature_degree = {self.quadrature_degree!r} must be ≥ 1")


def measure(mesh, model: MaterialModel, subdomain_data=None) -> ufl.Measure:
    """The cell measure with the model's quadrature degree."""
    return ufl.Measure("dx", domain=mesh, subdomain_data=subdomain_data,
                       metadata={"quadrature_degree": model.quadrature_degree})


def to_voigt(strain):
    """2 × 2 symmetric strain → ``[e11, e22, 2 e12]`` (engineering shear)."""
    return ufl.as_vector([strain[0, 0], strain[1, 1], 2 * strain[0, 1]])


def from_voigt(stress):
    """``[s11, s22, s12]`` → 2 × 2 symmetric stress."""
    return ufl.as_matrix([[stress[0], stress[2]], [stress[2], stress[1]]])


def deformation_gradient(u):
    return ufl.Identity(len(u)) + ufl.grad(u)


def green_lagrange(u):
    F = deformation_gradient(u)
    return 0.5 * (F.T * F - ufl.Identity(len(u)))


def small_strain(u):
    return ufl.sym(ufl.grad(u))


def bulk_modulus(stiffness):
    """Plane-strain bulk modulus of a 3 × 3 Voigt stiffness: (C11 + C22 + 2 C12) / 4 (MPa)."""
    return (stiffness[0, 0] + stiffness[1, 1] + 2 * stiffness[0, 1]) / 4


def second_piola(u, stiffness):
    """S = C : E (MPa), SVK in the element's axes."""
    return from_voigt(ufl.dot(stiffness, to_voigt(green_lagrange(u))))


def _barrier_active(J, model: MaterialModel):
    return ufl.lt(J, model.barrier_j0)


def has_barrier(model: MaterialModel) -> bool:
    """Whether the model carries the inversion barrier (SVK with J₀ set and a positive factor)."""
    return model.kind == "svk" and model.barrier_j0 is not None and model.barrier_factor > 0


def barrier_piola(u, stiffness, model: MaterialModel):
    """The inversion barrier's stress κ ln(J/J₀) F⁻ᵀ below J₀, zero above (MPa)."""
    F = deformation_gradient(u)
    J = ufl.det(F)
    kappa = model.barrier_factor * bulk_modulus(stiffness)
    return ufl.conditional(_barrier_active(J, model), kappa * ufl.ln(J / model.barrier_j0), 0.0) * ufl.inv(F).T


def barrier_energy_density(u, stiffness, model: MaterialModel):
    """½ κ (ln(J/J₀))² below J₀, zero above (MPa = pJ/µm³)."""
    J = ufl.det(deformation_gradient(u))
    kappa = model.barrier_factor * bulk_modulus(stiffness)
    return ufl.conditional(_barrier_active(J, model), 0.5 * kappa * ufl.ln(J / model.barrier_j0) ** 2, 0.0)


def first_piola(u, stiffness, model: MaterialModel):
    """P = F S (+ the inversion barrier's κ ln(J/J₀) F⁻ᵀ below J₀), MPa."""
    P = deformation_gradient(u) * second_piola(u, stiffness)
    if has_barrier(model):
        P = P + barrier_piola(u, stiffness, model)
    return P


def linear_stress(u, stiffness):
    """σ = C : ε (MPa), the small-strain law."""
    return from_voigt(ufl.dot(stiffness, to_voigt(small_strain(u))))


def strain_energy_density(u, stiffness, model: MaterialModel):
    """W (MPa = pJ/µm³): ½ E:C:E (+ barrier) for SVK, ½ ε:C:ε for the linear law."""
    if model.kind == "linear":
        eps = to_voigt(small_strain(u))
        return 0.5 * ufl.dot(eps, ufl.dot(stiffness, eps))
    E = to_voigt(green_lagrange(u))
    W = 0.5 * ufl.dot(E, ufl.dot(stiffness, E))
    if has_barrier(model):
        W = W + barrier_energy_density(u, stiffness, model)
    return W


def _barrier_measure(dx, model: MaterialModel):
    return dx.reconstruct(metadata={"quadrature_degree": model.barrier_quadrature_degree})


def strain_energy(u, stiffness, model: MaterialModel, dx, barrier_dx=None):
    """The strain energy form ∫ W dX (pJ per µm of depth); the barrier on its own finer rule.

    ``barrier_dx`` restricts the barrier term to a measure of its own (see
    :func:`internal_force_form`).
    """
    if not has_barrier(model):
        return strain_energy_density(u, stiffness, model) * dx
    E = to_voigt(green_lagrange(u))
    return (0.5 * ufl.dot(E, ufl.dot(stiffness, E)) * dx
            + barrier_energy_density(u, stiffness, model) * (barrier_dx or _barrier_measure(dx, model)))


def stress(u, stiffness, model: MaterialModel):
    """The stress that does work on ∇w: P for SVK, σ for the linear law (MPa)."""
    return linear_stress(u, stiffness) if model.kind == "linear" else first_piola(u, stiffness, model)


def barrier_measure(mesh, model: MaterialModel, cell_tags=None, tag: int = 1) -> ufl.Measure:
    """The measure of the barrier term: the finer rule, over the cells tagged ``tag`` if tags are given.

    The barrier is zero unless det F < J₀; restricting its (costlier, 6-point) integral to the cells
    that are compressed at all keeps the assembly as cheap as plain SVK elsewhere.
    """
    measure = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags,
                          metadata={"quadrature_degree": model.barrier_quadrature_degree})
    return measure(tag) if cell_tags is not None else measure


def internal_force_form(u, w, stiffness, model: MaterialModel, dx, barrier_dx=None):
    """∫ P(u) : ∇w dX — the residual whose assembled vector is the internal force (µN).

    The inversion barrier is integrated on its own, finer rule (``barrier_quadrature_degree``): in
    a 6-node triangle det F varies within the element, and a mid-side node pushed inward can
    drive det F to zero near an edge while the three points of the degree-2 rule still see
    J ≈ 1; the six points of the degree-4 rule lie close to the vertices and mid-edges.
    ``barrier_dx`` (from :func:`barrier_measure`) restricts that term to some cells.
    """
    if not has_barrier(model):
        return ufl.inner(stress(u, stiffness, model), ufl.grad(w)) * dx
    svk = deformation_gradient(u) * second_piola(u, stiffness)
    return ufl.inner(svk, ufl.grad(w)) * dx + barrier_force_form(u, w, stiffness, model, barrier_dx or _barrier_measure(dx, model))


def barrier_force_form(u, w, stiffness, model: MaterialModel, barrier_dx):
    """The inversion barrier's part of the internal force, ∫ P_barrier : ∇w dX over ``barrier_dx``.

    ``None`` when the model has no barrier (linear law, ``barrier_j0=None`` or a zero factor).
    The explicit solver's compiled kernel (:mod:`dolfdens.native.forces`) does the SVK part
    and adds this one from UFL.
    """
    if not has_barrier(model):
        return None
    return ufl.inner(barrier_piola(u, stiffness, model), ufl.grad(w)) * barrier_dx


def cauchy_stress(u, stiffness, model: MaterialModel):
    """σ = P Fᵀ / J (MPa) for output; the linear law's σ for ``kind='linear'``."""
    if model.kind == "linear":
        return linear_stress(u, stiffness)
    F = deformation_gradient(u)
    return first_piola(u, stiffness, model) * F.T / ufl.det(F)


def von_mises_in_plane(sigma):
    """Scalar stress measure for pictures (MPa): ``sqrt(σ11² − σ11σ22 + σ22² + 3σ12²)``.

    The plane-strain table carries no out-of-plane column of the stiffness, so σ33 is not known
    and the measure uses the in-plane components only.
    """
    return ufl.sqrt(sigma[0, 0] ** 2 - sigma[0, 0] * sigma[1, 1] + sigma[1, 1] ** 2 + 3 * sigma[0, 1] ** 2)


# ------------------------------------------------------------------------------------------
# plain-numpy helpers on stiffness arrays (n, 3, 3); rotation into tissue axes is
# dolfdens.micromechanics.rotate_plane_strain


def isotropic_plane_strain(young: float, poisson: float) -> np.ndarray:
    """3 × 3 plane-strain stiffness (MPa) of an isotropic material, Voigt [11, 22, 12]."""
    lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = young / (2 * (1 + poisson))
    return np.array([[lam + 2 * mu, lam, 0.0], [lam, lam + 2 * mu, 0.0], [0.0, 0.0, mu]])


def stiffness_function(mesh, stiffness) -> "dolfinx.fem.Function":
    """A DG0 tensor Function (3 × 3 per cell, MPa) from one stiffness or one per local cell.

    ``stiffness`` is (3, 3) for all cells, or (n_local_cells, 3, 3) for the owned and ghost cells in
    local order. :func:`stiffness_values` is the inverse.
    """
    import dolfinx.fem

    from dolfdens import _compat

    Q = _compat.function_space(mesh, "DG", 0, (3, 3))
    function = dolfinx.fem.Function(Q, name="stiffness")
    assign_stiffness(function, stiffness)
    return function


def assign_stiffness(function: "dolfinx.fem.Function", stiffness) -> None:
    """Write one stiffness (3, 3), or one per local cell (n_local_cells, 3, 3), into the DG0 field
    ``function`` in place (MPa)."""
    cell_dofs = _stiffness_cell_dofs(function)
    n_cells = len(cell_dofs)
    values = np.broadcast_to(np.asarray(stiffness, dtype=float), (n_cells, 3, 3))
    function.x.array.reshape(-1, 9)[cell_dofs] = values.reshape(n_cells, 9)


def stiffness_values(function: "dolfinx.fem.Function") -> np.ndarray:
    """The (n_local_cells, 3, 3) Voigt stiffness (MPa) of every local cell (owned and ghost, local
    order) of a DG0 field made by :func:`stiffness_function`."""
    return function.x.array.reshape(-1, 9)[_stiffness_cell_dofs(function)].reshape(-1, 3, 3)


def _stiffness_cell_dofs(function) -> np.ndarray:
    from dolfdens import _compat

    return _compat.dofmap_array(function.function_space)[:, 0]

"""Orthotropic plane-strain cell-wall material in UFL (docs/mechanics.md, "Cell-wall material").

Every law works in the element's material axes with a per-cell stiffness ``C`` (3 × 3, MPa, 2-D
Voigt notation ``[11, 22, 12]`` with engineering shear) already rotated into tissue axes
(x = T, y = R): the micromechanics gives each tracheid its wall stiffness and each element its
wall orientation. Three laws (``MaterialModel.law``):

``"hencky"`` (default)
    Hyperelastic in the logarithmic strain: W = ½ H : C : H with H = ½ ln(FᵀF), S = ∂W/∂E,
    P = F S. It equals the linear orthotropic law at first order in the strain and, like the
    corotational elastic response of ABAQUS/Explicit with NLGEOM, it does not soften in
    compression: in uniaxial strain P = C₂₂ ln λ / λ rises monotonically as λ → 0. In 2-D the
    logarithm has an eigenvector-free closed form (:func:`log_right_stretch`); S is its exact
    derivative, taken by UFL (``ufl.diff`` of W with FᵀF a variable: C and ln(FᵀF) are not
    coaxial when C is anisotropic).
``"svk"``
    Saint Venant–Kirchhoff: S = C : E with E = ½(FᵀF − I). It softens without bound in compression
    (the uniaxial stress peaks at the stretch 1/√3 and then falls), so it carries the inversion
    barrier below by default.
``"linear"``
    Small strain, σ = C : ε (for comparison and benchmarks).

The first Piola stress ``P = F S`` drives the internal force ``∫ P : ∇w dX``.

Inversion barrier
-----------------
A volumetric barrier that is *identically zero* for J ≥ J₀ and grows without bound as J → 0::

    W_barrier(J) = ½ κ (ln(J / J₀))²   for J < J₀,   0 otherwise,

with κ the element's plane-strain bulk modulus ``(C11 + C22 + 2 C12) / 4`` times a factor
(default 3). It is C¹ at J₀ (value and slope zero), so for every state with J ≥ J₀ the response is
the bare law; its stress is ``P_barrier = κ ln(J/J₀) F⁻ᵀ`` (J < J₀). Both large-strain laws carry
it by default (:data:`DEFAULT_BARRIER_J0`). For SVK (J₀ = 0.7) it must take over before SVK's
compressive peak at λ = 1/√3 ≈ 0.58, also when the material expands sideways, so that the tangent
stays positive down to J → 0. The Hencky law resists volume collapse by itself (its energy grows
like (ln J)² as J → 0), but only where its quadrature points see it: a mid-side node pushed
through its edge inverts the element next to that edge while the three points of the degree-2
rule still see J ≈ 0.4, and an element folded at a corner has det F → 0 at that vertex alone.
The barrier is integrated on the nodal rule (:func:`dolfdens.p2_element.quadrature`: the six nodes
and the centroid), so it sees det F wherever the health check does (tests/solvers/test_explicit.py
pushes a mid-side node through its edge: the element holds ten times the push that inverts it
under a barrier on the six interior points of degree 4). For Hencky it
starts at J₀ = 0.5, so that the law is the bare Hencky law down to half the wall's volume.

Units: stiffness MPa, stress MPa, strain energy density MPa = pJ/µm³.
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import ufl

from dolfdens import p2_element

if TYPE_CHECKING:
    import dolfinx.fem

#: Default quadrature degree: 3 points per triangle, as ABAQUS CPE6M.
DEFAULT_QUADRATURE_DEGREE = 2


#: The wall laws, by name.
LAWS = ("hencky", "svk", "linear")

#: J₀ of the inversion barrier each large-strain law carries by default (see the module docstring).
DEFAULT_BARRIER_J0 = {"hencky": 0.5, "svk": 0.7, "linear": None}

#: Below this value of s (the squared relative spread of FᵀF's eigenvalues, see
#: :func:`log_right_stretch`) the logarithm uses its series: its closed form divides by √s.
LOG_SERIES_BELOW = 1e-3


@dataclasses.dataclass(frozen=True)
class MaterialModel:
    """Choices of the constitutive law (not the data: that is the stiffness field).

    Parameters
    ----------
    law
        ``"hencky"`` (logarithmic strain, default), ``"svk"`` (Saint Venant–Kirchhoff) or
        ``"linear"`` (small strain, for comparison and benchmarks).
    barrier_j0
        J₀ of the inversion barrier (0 < J₀ < 1) of the large-strain laws; ``None`` switches the
        barrier off; ``"default"`` takes the law's :data:`DEFAULT_BARRIER_J0` (0.5 for Hencky,
        0.7 for SVK).
    barrier_factor
        κ as a multiple of the element's plane-strain bulk modulus.
    quadrature_degree
        Quadrature degree of the internal-force form (2 = 3 points per triangle).
    barrier_rule
        Quadrature rule of the inversion barrier's term: ``"nodal"`` (default: the six nodes and the
        centroid, so that the barrier sees det F wherever the health check does) or a degree.
    """

    law: str = "hencky"
    barrier_j0: float | None | str = "default"
    barrier_factor: float = 3.0
    quadrature_degree: int = DEFAULT_QUADRATURE_DEGREE
    barrier_rule: int | str = "nodal"

    def __post_init__(self):
        from dolfdens.errors import InputError

        if self.law not in LAWS:
            raise InputError(f"material law {self.law!r} is not known; use one of {', '.join(map(repr, LAWS))}")
        if self.barrier_j0 == "default":
            object.__setattr__(self, "barrier_j0", DEFAULT_BARRIER_J0[self.law])
        if self.barrier_j0 is not None and not (isinstance(self.barrier_j0, (int, float))
                                                and 0.0 < self.barrier_j0 < 1.0):
            raise InputError(f"barrier_j0 = {self.barrier_j0!r} must lie in (0, 1) (or be None)")
        if self.barrier_factor < 0:
            raise InputError(f"barrier_factor = {self.barrier_factor!r} must be ≥ 0")
        if self.quadrature_degree < 1:
            raise InputError(f"quadrature_degree = {self.quadrature_degree!r} must be ≥ 1")
        if not (self.barrier_rule == "nodal" or (isinstance(self.barrier_rule, int) and self.barrier_rule >= 1)):
            raise InputError(f"barrier_rule = {self.barrier_rule!r}: use 'nodal' or a quadrature degree ≥ 1")

    @property
    def linear(self) -> bool:
        """Whether the law is the small-strain one."""
        return self.law == "linear"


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


def log_right_stretch(C):
    """ln U = ½ ln C of a symmetric 2 × 2 UFL tensor C = FᵀF, without eigenvectors.

    With m = tr C / 2, r² = ((C11 − C22)/2)² + C12² and s = r²/m² the eigenvalues of C are m ± r,
    and ln C = ½ ln(det C) I + g(s) (C − m I)/m with g(s) = atanh(√s)/√s, whose series
    1 + s/3 + s²/5 + s³/7 + s⁴/9 is used for s < :data:`LOG_SERIES_BELOW` (√s itself must not
    appear near C = I: its derivative is infinite there, and the tangent at u = 0 would be NaN).
    The off-diagonal entry enters as (C12 + C21)/2, so that derivatives with respect to C come
    out symmetric.
    """
    c12 = 0.5 * (C[0, 1] + C[1, 0])
    m = 0.5 * (C[0, 0] + C[1, 1])
    s = (0.25 * (C[0, 0] - C[1, 1]) ** 2 + c12 ** 2) / m ** 2
    det = C[0, 0] * C[1, 1] - c12 ** 2
    series = 1 + s / 3 + s ** 2 / 5 + s ** 3 / 7 + s ** 4 / 9
    root = ufl.sqrt(ufl.max_value(s, LOG_SERIES_BELOW))  # finite, with a finite derivative, on both branches
    exact = 0.5 * ufl.ln((1 + root) / (1 - root)) / root
    g = ufl.conditional(ufl.lt(s, LOG_SERIES_BELOW), series, exact)
    I = ufl.Identity(2)
    symmetric = ufl.as_matrix([[C[0, 0], c12], [c12, C[1, 1]]])
    return 0.25 * ufl.ln(det) * I + 0.5 * g * (symmetric - m * I) / m


def hencky_strain(u):
    """H = ½ ln(FᵀF), the logarithmic (Hencky) strain in the reference axes (ABAQUS's LE is the
    same strain in the current axes, R H Rᵀ)."""
    F = deformation_gradient(u)
    return log_right_stretch(F.T * F)


def _hencky_energy_and_stress(u, stiffness):
    F = deformation_gradient(u)
    C = ufl.variable(F.T * F)
    h = to_voigt(log_right_stretch(C))
    W = 0.5 * ufl.dot(h, ufl.dot(stiffness, h))
    return W, 2 * ufl.diff(W, C)


def second_piola(u, stiffness, law: str = "svk"):
    """S = ∂W/∂E (MPa) of the law: C : E for SVK, the exact derivative of ½ H : C : H for Hencky."""
    if law == "hencky":
        return _hencky_energy_and_stress(u, stiffness)[1]
    if law != "svk":
        raise ValueError(f"second_piola is defined for 'svk' and 'hencky', not {law!r}")
    return from_voigt(ufl.dot(stiffness, to_voigt(green_lagrange(u))))


def wall_energy_density(u, stiffness, law: str):
    """W of the law alone, without the barrier (MPa = pJ/µm³)."""
    if law == "linear":
        eps = to_voigt(small_strain(u))
        return 0.5 * ufl.dot(eps, ufl.dot(stiffness, eps))
    if law == "hencky":
        return _hencky_energy_and_stress(u, stiffness)[0]
    E = to_voigt(green_lagrange(u))
    return 0.5 * ufl.dot(E, ufl.dot(stiffness, E))


def wall_stress(u, stiffness, law: str):
    """The stress of the law alone that does work on ∇w (MPa): P = F S, or σ for the linear law."""
    if law == "linear":
        return linear_stress(u, stiffness)
    return deformation_gradient(u) * second_piola(u, stiffness, law)


def _barrier_active(J, model: MaterialModel):
    return ufl.lt(J, model.barrier_j0)


def has_barrier(model: MaterialModel) -> bool:
    """Whether the model carries the inversion barrier (a large-strain law with J₀ set and a
    positive factor)."""
    return not model.linear and model.barrier_j0 is not None and model.barrier_factor > 0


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
    """P = F S of the law (+ the inversion barrier's κ ln(J/J₀) F⁻ᵀ below J₀), MPa."""
    P = wall_stress(u, stiffness, model.law)
    if has_barrier(model):
        P = P + barrier_piola(u, stiffness, model)
    return P


def linear_stress(u, stiffness):
    """σ = C : ε (MPa), the small-strain law."""
    return from_voigt(ufl.dot(stiffness, to_voigt(small_strain(u))))


def strain_energy_density(u, stiffness, model: MaterialModel):
    """W (MPa = pJ/µm³) of the law, with the barrier where the model carries it."""
    W = wall_energy_density(u, stiffness, model.law)
    if has_barrier(model):
        W = W + barrier_energy_density(u, stiffness, model)
    return W


def _barrier_measure(dx, model: MaterialModel):
    return dx.reconstruct(metadata=p2_element.measure_metadata(model.barrier_rule))


def strain_energy(u, stiffness, model: MaterialModel, dx, barrier_dx=None):
    """The strain energy form ∫ W dX (pJ per µm of depth); the barrier on its own finer rule.

    ``barrier_dx`` restricts the barrier term to a measure of its own (see
    :func:`internal_force_form`).
    """
    if not has_barrier(model):
        return strain_energy_density(u, stiffness, model) * dx
    return (wall_energy_density(u, stiffness, model.law) * dx
            + barrier_energy_density(u, stiffness, model) * (barrier_dx or _barrier_measure(dx, model)))


def stress(u, stiffness, model: MaterialModel):
    """The stress that does work on ∇w: P for the large-strain laws, σ for the linear law (MPa)."""
    return first_piola(u, stiffness, model)


def barrier_measure(mesh, model: MaterialModel, cell_tags=None, tag: int = 1) -> ufl.Measure:
    """The measure of the barrier term: the finer rule, over the cells tagged ``tag`` if tags are given.

    The barrier is zero unless det F < J₀; restricting its (costlier, 6-point) integral to the cells
    that are compressed at all keeps the assembly as cheap as plain SVK elsewhere.
    """
    measure = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags,
                          metadata=p2_element.measure_metadata(model.barrier_rule))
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
    wall = ufl.inner(wall_stress(u, stiffness, model.law), ufl.grad(w)) * dx
    return wall + barrier_force_form(u, w, stiffness, model, barrier_dx or _barrier_measure(dx, model))


def barrier_force_form(u, w, stiffness, model: MaterialModel, barrier_dx):
    """The inversion barrier's part of the internal force, ∫ P_barrier : ∇w dX over ``barrier_dx``.

    ``None`` when the model has no barrier (linear law, ``barrier_j0=None`` or a zero factor).
    The explicit solver's compiled kernel (:mod:`dolfdens.native.forces`) has a kernel of its
    own for it.
    """
    if not has_barrier(model):
        return None
    return ufl.inner(barrier_piola(u, stiffness, model), ufl.grad(w)) * barrier_dx


def elasticity_tensor(u, stiffness, model: MaterialModel, barrier: bool = False):
    """A = ∂P/∂F = ∂²W/∂F∂F of the law (or, with ``barrier``, of the inversion barrier alone) as a
    UFL 16-vector [A_iJkL] in the order i, J, k, L (MPa): the material and geometric stiffness of
    the current state together, for element tangents and the acoustic tensor A_iJkL n_J n_L."""
    F = ufl.variable(ufl.Identity(2) + ufl.grad(u))
    if barrier:
        J = ufl.det(F)
        kappa = model.barrier_factor * bulk_modulus(stiffness)
        W = ufl.conditional(ufl.lt(J, model.barrier_j0), 0.5 * kappa * ufl.ln(J / model.barrier_j0) ** 2, 0.0)
    elif model.law == "hencky":
        h = to_voigt(log_right_stretch(F.T * F))
        W = 0.5 * ufl.dot(h, ufl.dot(stiffness, h))
    elif model.law == "svk":
        E = to_voigt(0.5 * (F.T * F - ufl.Identity(2)))
        W = 0.5 * ufl.dot(E, ufl.dot(stiffness, E))
    else:
        eps = to_voigt(ufl.sym(F - ufl.Identity(2)))
        W = 0.5 * ufl.dot(eps, ufl.dot(stiffness, eps))
    A = ufl.diff(ufl.diff(W, F), F)
    return ufl.as_vector([A[i, j, k, m] for i in range(2) for j in range(2) for k in range(2) for m in range(2)])


def cauchy_stress(u, stiffness, model: MaterialModel):
    """σ = P Fᵀ / J (MPa) for output; the linear law's σ for ``law='linear'``."""
    if model.linear:
        return linear_stress(u, stiffness)
    F = deformation_gradient(u)
    return first_piola(u, stiffness, model) * F.T / ufl.det(F)


def logarithmic_strain(u, model: MaterialModel):
    """The logarithmic strain in the current axes, LE = ½ ln(F Fᵀ) = R H Rᵀ, as ABAQUS/Explicit
    reports it with NLGEOM (dimensionless); the small strain ε for the linear law."""
    if model.linear:
        return small_strain(u)
    F = deformation_gradient(u)
    return log_right_stretch(F * F.T)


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

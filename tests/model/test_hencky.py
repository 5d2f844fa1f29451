"""The Hencky wall law in heavy compression (docs/mechanics.md, "Cell-wall material"): it does not
soften, its small-strain tangent is the linear law's, and where it stays elliptic — over the
stiffness range of the micromechanics table (dry and wet, intact and delignified, walls 1–8 µm)."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.micromechanics import cml_plane_strain_stiffness, plane_strain_stiffness_table, rotate_plane_strain
from dolfdens.model import materials

from tests.mechanics_util import dense_array, rectangle
from tests.model.test_materials import exact_first_piola

#: Every corner of the table's range, and the CML (MPa; wall axes: 1 = along the wall, 2 = across).
TABLE = {f"wall {w:g} µm, ω = {moisture:.0%}, red = {red:g}": plane_strain_stiffness_table(np.array([w]), moisture, red)[0]
         for w in (1.0, 2.0, 4.0, 8.0) for moisture in (0.0, 0.3) for red in (0.2, 1.0)}
TABLE["CML dry"] = cml_plane_strain_stiffness(0.0, 1.0)
TABLE["CML wet, red 0.2"] = cml_plane_strain_stiffness(0.3, 0.2)
STRETCHES = np.geomspace(1.0, 0.1, 40)


class PointProbe:
    """P and A = ∂P/∂F of a law for a homogeneous F on one cell (UFL expressions at its centre)."""

    def __init__(self, C: np.ndarray, model: materials.MaterialModel):
        self.mesh = rectangle(MPI.COMM_SELF, 1.0, 1.0, 1, 1)
        self.V = _compat.vector_function_space(self.mesh)
        self.X = self.V.tabulate_dof_coordinates()[:, :2]
        self.u = dolfinx.fem.Function(self.V)
        stiffness = materials.stiffness_function(self.mesh, C)
        centre = np.array([[1 / 3, 1 / 3]])
        self._P = dolfinx.fem.Expression(materials.first_piola(self.u, stiffness, model), centre)
        self._A = dolfinx.fem.Expression(materials.elasticity_tensor(self.u, stiffness, model), centre)
        self._A_barrier = (dolfinx.fem.Expression(materials.elasticity_tensor(self.u, stiffness, model, barrier=True),
                                                  centre) if materials.has_barrier(model) else None)

    def _at(self, F, expression):
        self.u.x.array[:] = (self.X @ (np.asarray(F) - np.eye(2)).T).ravel()
        return _compat.eval_expression(expression, self.mesh, np.array([0], dtype=np.int32))[0]

    def first_piola(self, F) -> np.ndarray:
        return self._at(F, self._P).reshape(2, 2)

    def elasticity(self, F) -> np.ndarray:
        A = self._at(F, self._A)
        if self._A_barrier is not None:
            A = A + self._at(F, self._A_barrier)
        return A.reshape(2, 2, 2, 2)


def smallest_acoustic_eigenvalue(A: np.ndarray, n_directions: int = 90) -> float:
    """min over unit n of λ_min(Q(n)), Q_ik = A_iJkL n_J n_L (MPa): negative where ellipticity is lost."""
    angles = np.linspace(0.0, np.pi, n_directions, endpoint=False)
    n = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    Q = np.einsum("iJkL,dJ,dL->dik", A, n, n)
    return float(np.linalg.eigvalsh(0.5 * (Q + Q.transpose(0, 2, 1)))[:, 0].min())


def test_small_strain_tangent_is_the_linear_law():
    """At u = 0 the assembled Hencky tangent is the linear law's stiffness matrix (rotated C)."""
    mesh = rectangle(MPI.COMM_SELF, 4.0, 3.0, 4, 3, "crossed")
    V = _compat.vector_function_space(mesh)
    C = rotate_plane_strain(TABLE["wall 2 µm, ω = 0%, red = 1"], 0.4)
    stiffness = materials.stiffness_function(mesh, C)
    u, w, du = dolfinx.fem.Function(V), ufl.TestFunction(V), ufl.TrialFunction(V)
    hencky = materials.MaterialModel("hencky")
    dx = materials.measure(mesh, hencky)
    tangent = ufl.derivative(materials.internal_force_form(u, w, stiffness, hencky, dx), u, du)
    linear = materials.internal_force_form(du, w, stiffness, materials.MaterialModel("linear"), dx)
    K, K0 = (dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(form)) for form in (tangent, linear))
    K.assemble()
    K0.assemble()
    a, b = dense_array(K), dense_array(K0)
    assert np.isfinite(a).all()  # no bare √s in the logarithm: its derivative would be NaN here
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize("F", [np.diag([1.0, 0.1]), np.array([[0.3, 0.9], [0.0, 0.2]]),
                               np.array([[0.95, -0.2], [0.4, 0.12]]), np.eye(2) + 1e-7 * np.array([[1, 2], [0, -1]])],
                         ids=["squash 0.1", "squashed shear", "rotated crush", "near identity"])
def test_ufl_law_is_the_eigenvector_form_in_heavy_compression(F):
    C = rotate_plane_strain(TABLE["wall 1 µm, ω = 30%, red = 0.2"], 0.7)
    probe = PointProbe(C, materials.MaterialModel("hencky", barrier_j0=None))
    expected = exact_first_piola(F, C, "hencky")
    # any law evaluated from F = I + ∇u carries an absolute error of round-off times C near F = I
    tolerance = max(1e-10 * np.abs(expected).max(), 1e-15 * np.abs(C).max())
    np.testing.assert_allclose(probe.first_piola(F), expected, rtol=0, atol=tolerance)


@pytest.mark.parametrize("barrier", [None, 0.7], ids=["bare law", "with the barrier (default)"])
@pytest.mark.parametrize("name", list(TABLE))
def test_first_piola_is_monotone_in_uniaxial_strain_and_stress(name, barrier):
    """λ from 1 down to 0.1, along the wall, across it and at 45°: in uniaxial strain (lateral
    stretch held at 1, the densification case) and uniaxial stress (lateral stress zero) the
    first Piola stress along λ rises monotonically with λ — it never softens."""
    model = materials.MaterialModel("hencky", barrier_j0=barrier)
    for angle in (0.0, np.pi / 4, np.pi / 2):
        C = rotate_plane_strain(TABLE[name][None], np.array([angle]))[0]
        probe = PointProbe(C, model)
        strain = np.array([probe.first_piola(np.diag([1.0, lam]))[1, 1] for lam in STRETCHES])
        assert np.all(np.diff(strain) < 0), (angle, strain)  # λ falls along STRETCHES
        # uniaxial stress: the lateral stretch μ (and shear γ, for a rotated C) that free the sides,
        # found with the eigenvector-form law in numpy, then checked against the UFL law
        stress, lateral = [], np.array([1.0, 0.0])
        for lam in STRETCHES:
            for _ in range(30):  # Newton on (P11, P21) = 0 over (μ, γ), F = [[μ, 0], [γ, λ]]
                F = np.array([[lateral[0], 0.0], [lateral[1], lam]])
                residual = exact_first_piola(F, C, "hencky")[[0, 1], [0, 0]] if barrier is None else probe.first_piola(F)[[0, 1], [0, 0]]
                if np.abs(residual).max() < 1e-9 * np.abs(C).max():
                    break
                A = probe.elasticity(F)
                jacobian = np.array([[A[0, 0, 0, 0], A[0, 0, 1, 0]], [A[1, 0, 0, 0], A[1, 0, 1, 0]]])
                lateral = lateral - np.linalg.solve(jacobian, residual)
            P = probe.first_piola(np.array([[lateral[0], 0.0], [lateral[1], lam]]))
            assert abs(P[0, 0]) < 1e-6 * np.abs(C).max() and abs(P[1, 0]) < 1e-6 * np.abs(C).max()
            stress.append(P[1, 1])
        assert np.all(np.diff(stress) < 0), (angle, stress)


def ellipticity_onset(probe: PointProbe, stretches=np.linspace(1.0, 0.1, 91)) -> float | None:
    """The first λ of uniaxial strain F = diag(1, λ) at which the acoustic tensor is not positive."""
    for lam in stretches:
        if smallest_acoustic_eigenvalue(probe.elasticity(np.diag([1.0, lam]))) <= 0:
            return float(lam)
    return None


@pytest.mark.parametrize("name", list(TABLE))
def test_where_the_law_is_elliptic(name):
    """The acoustic tensor A_iJkL n_J n_L over sampled states, as docs/mechanics.md states it:

    * positive definite for every state with principal stretches within 5 % of 1 (any rotation);
    * positive definite in uniaxial strain across the wall (the walls' crush mode) down to
      λ = 0.1 (the isotropic CML down to 0.12);
    * along the wall it is lost only once the compressive Kirchhoff stress there exceeds twice
      the wall's in-plane shear modulus (kinking of the stiff direction), and never before SVK
      loses it.
    """
    C = TABLE[name]
    hencky = PointProbe(C, materials.MaterialModel("hencky", barrier_j0=None))
    rng = np.random.default_rng(7)
    for _ in range(20):
        stretch = rng.uniform(0.95, 1.05, 2)
        a, b = rng.uniform(0, np.pi, 2)
        R = lambda t: np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])  # noqa: E731
        F = R(a) @ np.diag(stretch) @ R(b)
        assert smallest_acoustic_eigenvalue(hencky.elasticity(F)) > 0
    onset_across = ellipticity_onset(hencky)  # across the wall (its normal along y)
    assert onset_across is None or (name.startswith("CML") and onset_across < 0.12)
    along = rotate_plane_strain(C[None], np.array([np.pi / 2]))[0]  # the wall's own direction along y
    hencky_along = PointProbe(along, materials.MaterialModel("hencky", barrier_j0=None))
    svk_along = PointProbe(along, materials.MaterialModel("svk", barrier_j0=None))
    onset = ellipticity_onset(hencky_along)
    if onset is not None:
        kirchhoff = hencky_along.first_piola(np.diag([1.0, onset]))[1, 1] * onset
        assert -kirchhoff > 2.0 * along[2, 2]
        assert onset <= ellipticity_onset(svk_along)

"""The internal force of :mod:`dolfdens.model.materials`, compiled from C for the explicit step.

The explicit step evaluates ∫ P(u) : ∇w dX once per increment; through dolfinx's generic assembly
that costs a coefficient gather, a generated kernel that recomputes the reference geometry of
every element, and a scatter. In a total-Lagrangian law the geometry never changes, so this
module computes once, per cell and quadrature point, the gradients G = ∂N/∂X of the six P2 shape
functions and the weight w = weight · |det ∂X/∂ξ| (:func:`element_records`), and a small C loop
(``native_forces.c``) does the rest per step: gather u, F = I + Σ u ⊗ G, the SVK (or linear)
stress, and f −= Σ w P G. Same integrals, same quadrature rule (basix's, as FFCx uses), and no
geometry recomputed per step. (Storing (∂X/∂ξ)⁻¹ instead of G halves the records but was measured
12 % slower: the kernel is bound by arithmetic, not by memory.)

The UFL forms stay the definition: the kernel's internal force is checked against the assembled
UFL form in the tests (to round-off, orthotropic rotated C, large deformation, any degree), and
``ExplicitSettings(force_kernel="ufl")`` steps with dolfinx assembly instead. Only the plain
SVK/linear part is here; the inversion barrier (on the few watched cells) is still assembled
from UFL.

The C source is compiled with cffi (as FFCx compiles its kernels) on first use and cached under
``$DOLFDENS_CACHE_DIR`` (default ``~/.cache/dolfdens``), keyed by the source and the Python
version. Units: µm, MPa, µN (per µm of depth).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import os
import pathlib
import sys
import sysconfig
import tempfile

import numpy as np

SOURCE = pathlib.Path(__file__).with_name("native_forces.c")
#: Portable optimisation only: no -march=native (the cache may be shared by different machines)
#: and no -ffast-math (NaN must stay NaN for the health checks).
COMPILE_ARGS = ("-O3", "-std=c99")
_DECLARATION = ("void subtract_internal_forces(int64_t n_cells, int n_points, int linear, const int32_t *nodes, "
                "const double *records, const double *u, const double *v, double *force, double *damping); "
                "int native_lanes(void);")


class NativeKernelUnavailable(RuntimeError):
    """The C kernel could not be compiled or loaded (no C compiler, no cffi)."""


def cache_directory() -> pathlib.Path:
    """Where compiled kernels are kept: ``$DOLFDENS_CACHE_DIR`` or ``~/.cache/dolfdens``."""
    root = os.environ.get("DOLFDENS_CACHE_DIR")
    return pathlib.Path(root) if root else pathlib.Path.home() / ".cache" / "dolfdens"


@functools.lru_cache(maxsize=None)
def library():
    """The compiled module (``.lib``, ``.ffi``); compiled on first use, then loaded from the cache.

    Several MPI ranks may compile at once: each builds in a directory of its own and moves the
    finished shared object into place atomically (the same bytes whichever rank wins).
    """
    try:
        import cffi
    except ImportError as error:  # pragma: no cover - cffi comes with dolfinx
        raise NativeKernelUnavailable("cffi is not installed") from error
    source = SOURCE.read_text()
    key = hashlib.sha256("\n".join([source, _DECLARATION, *COMPILE_ARGS, sys.version]).encode()).hexdigest()[:16]
    name = f"_dolfdens_native_{key}"
    directory = cache_directory()
    target = directory / (name + sysconfig.get_config_var("EXT_SUFFIX"))
    if not target.exists():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=directory) as scratch:
                ffi = cffi.FFI()
                ffi.cdef(_DECLARATION)
                ffi.set_source(name, source, extra_compile_args=list(COMPILE_ARGS))
                built = pathlib.Path(ffi.compile(tmpdir=scratch))
                os.replace(built, target)
        except Exception as error:  # compiler missing or failing: say so, the caller may fall back
            raise NativeKernelUnavailable(f"compiling {SOURCE.name} failed: {error}") from error
    spec = importlib.util.spec_from_file_location(name, target)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def element_records(node_positions: np.ndarray, stiffness: np.ndarray, quadrature_degree: int,
                    viscosity: np.ndarray | None = None) -> np.ndarray:
    """Per-cell data of the kernel: per point G = ∂N/∂X (6 × 2) and w, then C (3 × 3) and η.

    Parameters
    ----------
    node_positions
        (n, 6, 2) reference positions of the P2 nodes (µm), DOLFINx node order.
    stiffness
        (n, 3, 3) Voigt stiffness per cell in tissue axes (MPa).
    quadrature_degree
        Degree of basix's default rule on the triangle (as FFCx uses for the UFL form).
    viscosity
        (n,) bulk-viscosity coefficient η per cell (kg/(µm·s) per µm of depth, i.e. µN·s/µm²): the
        damping force is ∫ η div v div w dX; default zero.

    Returns
    -------
    (n, 13 · n_points + 10) float64 array.
    """
    from dolfdens.solvers.stable import p2_reference_gradients, triangle_quadrature

    points, weights = triangle_quadrature(quadrature_degree)
    dN = p2_reference_gradients(points)  # (q, 6, 2) ∂N/∂ξ
    J = np.einsum("eak,qal->eqkl", node_positions, dN)  # ∂X_k/∂ξ_l
    detJ = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    if np.any(detJ == 0) or not np.all(np.isfinite(detJ)):
        raise ValueError("degenerate reference element (det ∂X/∂ξ = 0 or not finite)")
    G = np.einsum("qal,eqlk->eqak", dN, np.linalg.inv(J))  # ∂N_a/∂X_k
    n, q = detJ.shape
    records = np.empty((n, 13 * q + 10))
    per_point = records[:, : 13 * q].reshape(n, q, 13)
    per_point[..., :12] = G.reshape(n, q, 12)
    per_point[..., 12] = weights[None, :] * np.abs(detJ)
    records[:, 13 * q: 13 * q + 9] = np.asarray(stiffness, dtype=float).reshape(n, 9)
    records[:, -1] = 0.0 if viscosity is None else np.asarray(viscosity, dtype=float)
    return records


def batch_layout(nodes: np.ndarray, records: np.ndarray, lanes: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells in batches of ``lanes``, as the kernel reads them: nodes (n_padded, 6) int32 and
    records (batches, fields, lanes) float64; the last batch is padded with copies of the last cell
    (computed, never scattered)."""
    n = len(nodes)
    padded = -(-n // lanes) * lanes
    if n == 0:
        return np.zeros((0, 6), dtype=np.int32), np.zeros((0, records.shape[1], lanes))
    fill = np.full(padded - n, n - 1)
    order = np.concatenate([np.arange(n), fill]).astype(np.int64)
    batched_nodes = np.ascontiguousarray(nodes[order], dtype=np.int32)
    batched_records = np.ascontiguousarray(records[order].reshape(padded // lanes, lanes, -1).transpose(0, 2, 1))
    return batched_nodes, batched_records


@dataclasses.dataclass
class InternalForce:
    """The compiled internal force over a set of cells; :meth:`subtract` is the per-step call.

    Attributes
    ----------
    nodes
        (n, 6) local node indices of the cells (int32).
    records
        :func:`element_records` of the cells (laid out in the kernel's batches on construction).
    n_points
        Quadrature points per cell.
    linear
        Small-strain law instead of SVK.
    """

    nodes: np.ndarray
    records: np.ndarray
    n_points: int
    linear: bool

    def __post_init__(self):
        self.nodes = np.ascontiguousarray(self.nodes, dtype=np.int32)
        self.records = np.ascontiguousarray(self.records, dtype=np.float64)
        if self.nodes.ndim != 2 or self.nodes.shape[1] != 6:
            raise ValueError(f"nodes must be (n, 6), got {self.nodes.shape}")
        if self.records.shape != (len(self.nodes), 13 * self.n_points + 10):
            raise ValueError(f"records {self.records.shape} do not match {len(self.nodes)} cells of "
                             f"{self.n_points} points")
        module = library()
        self._function = module.lib.subtract_internal_forces
        self._ffi = module.ffi
        self._batched_nodes, self._batched_records = batch_layout(self.nodes, self.records, module.lib.native_lanes())
        self._nodes_pointer = self._ffi.cast("const int32_t *", self._batched_nodes.ctypes.data)
        self._records_pointer = self._ffi.cast("const double *", self._batched_records.ctypes.data)

    def subtract(self, u: np.ndarray, force: np.ndarray, velocity: np.ndarray | None = None,
                 damping: np.ndarray | None = None) -> None:
        """force −= f_int(u) for the flat local arrays (2 values per node, owned and ghost; µm, µN).

        With ``velocity`` (µm/s), also force −= d and damping += d for the bulk-viscosity force
        d = ∫ η div v div w dX (this rank's unassembled share, µN).
        """
        arrays = [u, force] + ([velocity, damping] if velocity is not None else [])
        if any(a.dtype != np.float64 or not a.flags.c_contiguous or a.size != u.size for a in arrays):
            raise TypeError("u, force (and velocity, damping) must be contiguous float64 arrays of one size")
        if self.nodes.size and u.size < 2 * (int(self._max_node) + 1):
            raise ValueError(f"the arrays ({u.size}) are too short for node {self._max_node}")
        cast = self._ffi.cast
        v = cast("const double *", velocity.ctypes.data) if velocity is not None else self._ffi.NULL
        d = cast("double *", damping.ctypes.data) if velocity is not None else self._ffi.NULL
        self._function(len(self.nodes), self.n_points, int(self.linear), self._nodes_pointer, self._records_pointer,
                       cast("const double *", u.ctypes.data), v, cast("double *", force.ctypes.data), d)

    def set_viscosity(self, viscosity: np.ndarray) -> None:
        """Set η per cell (n,) of the bulk viscosity (µN·s/µm²) in place."""
        viscosity = np.asarray(viscosity, dtype=float)
        if viscosity.shape != (len(self.nodes),):
            raise ValueError(f"viscosity must have one value per cell ({len(self.nodes)}), got {viscosity.shape}")
        self.records[:, -1] = viscosity
        lanes = self._batched_records.shape[2] if self._batched_records.size else 1
        padded = np.concatenate([viscosity, np.full(self._batched_nodes.shape[0] - len(viscosity),
                                                    viscosity[-1] if len(viscosity) else 0.0)])
        self._batched_records[:, -1, :] = padded.reshape(-1, lanes)

    @functools.cached_property
    def _max_node(self) -> int:
        return int(self.nodes.max()) if self.nodes.size else -1


def internal_force(nodes: np.ndarray, node_positions: np.ndarray, stiffness: np.ndarray, quadrature_degree: int,
                   linear: bool, viscosity: np.ndarray | None = None) -> InternalForce:
    """The compiled internal force of cells with ``nodes`` (n, 6), reference ``node_positions``
    (n, 6, 2) in µm and Voigt ``stiffness`` (n, 3, 3) in MPa, on basix's rule of ``quadrature_degree``;
    ``viscosity`` η per cell (µN·s/µm²) for the bulk viscosity (see :func:`element_records`)."""
    from dolfdens.solvers.stable import triangle_quadrature

    n_points = len(triangle_quadrature(quadrature_degree)[1])
    return InternalForce(nodes, element_records(node_positions, stiffness, quadrature_degree, viscosity),
                         n_points, linear)

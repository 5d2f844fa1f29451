/* Internal force of the cell-wall material (dolfdens.model.materials) over 6-node triangles.
 *
 * The same integrals as the UFL forms of materials.py, written out for the explicit step:
 *
 *   svk:     f_a,i = Σ_q w_q P_iJ(F_q) G_q,a,J,   F = I + Σ_a u_a ⊗ G_q,a,   P = F S,
 *            S = C : E (Voigt [11, 22, 12], engineering shear), E = ½ (FᵀF − I);
 *   hencky:  the same with S = ∂W/∂E of W = ½ H : C : H, H = ½ ln(FᵀF) (see hencky_stress below);
 *   linear:  f_a,i = Σ_q w_q σ_iJ G_q,a,J,        σ = C : ε,  ε = sym(Σ_a u_a ⊗ G_q,a).
 *
 * G_q,a = ∂N_a/∂X at quadrature point q of the reference (undeformed) element and
 * w_q = weight · |det ∂X/∂ξ| are computed once (total Lagrangian form); C is the cell's 3 × 3
 * Voigt stiffness in tissue axes. The internal force is *subtracted* from `force` (the stepper's
 * force vector is external minus internal).
 *
 * With a velocity `v`, the linear bulk viscosity of the stepper is subtracted in the same pass,
 *
 *   d_a,i = Σ_q w_q η (div v)_q G_q,a,i,   div v = Σ_a v_a · G_q,a,
 *
 * (the form ∫ η div v div w dX on the reference element, η per cell) and also added into
 * `damping`, which then holds this rank's unassembled share of the damping force.
 *
 * Cells go in batches of LANES, one cell per lane of a vector of doubles (GCC vector extensions:
 * the same element-wise IEEE operations as scalar code, so every lane width gives the same bits;
 * on x86-64 an AVX2 clone is picked at run time where the CPU has it, and SSE2 otherwise).
 * Layout of `records`, per batch: the fields one after another, each as LANES values (one per
 * cell): n_points × [G (6 × 2, row-major), w], then C (3 × 3, row-major), then η — 13 n_points + 10
 * fields.
 * `nodes` holds the six local node indices of each cell (DOLFINx P2 order), padded to whole
 * batches; dof i of node a is 2 a + i. The scatter adds cell by cell in order, and only for the
 * `n_cells` real cells, so a node shared by cells of one batch gets their sum in cell order.
 * Units: µm, MPa, µN (per µm of depth).
 */
#include <math.h>
#include <stdint.h>

#include "internal_force.h"

#if defined(__GNUC__) && !defined(__clang__)
/* GCC 12 takes the element-wise vector initialisers of the gather below for reads of an
 * uninitialised vector (a false "may be used uninitialized" in the AVX2 clone) */
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#define LANES 4 /* the gather below is written out for four lanes */
typedef double vd __attribute__((vector_size(LANES * sizeof(double)), aligned(sizeof(double))));

/* Below this s the logarithm's coefficients use their series (as LOG_SERIES_BELOW in materials.py). */
#define LOG_SERIES_BELOW 1e-3

/* The scalar coefficients of the Hencky law at one point, from the invariants of C = FᵀF:
 * m = tr C / 2, r2 = ((C11 − C22)/2)² + C12², det = det C, s = r2/m² (eigenvalues m ± r).
 *
 *   ln C = ½ ln(det) I + g(s) (C − m I)/m,          g(s) = atanh(√s)/√s,
 *
 * and the derivative of the logarithm applied to a symmetric T (Daleckii–Krein, written without
 * eigenvectors; D = C − m I, D² = r2 I, Q the part of T orthogonal to I and D):
 *
 *   D ln(C)[T] = (m/det) T − (tr T D + (T:D) I)/(2 det) + a (T − ½ tr T I) − ½ b (T:D) D,
 *
 * with a = g/m − m/det and b = a/r2. Both vanish as s → 0 and b stays finite: for s below
 * LOG_SERIES_BELOW, g = Σ s^k/(2k+1) and b = −(1/m³) Σ_{k≥1} (2k/(2k+1)) s^(k−1) (four terms
 * each; the next ones are below 1e-15 there), a = b r2. */
static inline void hencky_coefficients(double m, double r2, double det, double *half_log_det, double *g,
                                       double *a, double *b)
{
    const double s = r2 / (m * m);
    *half_log_det = 0.5 * log(det);
    if (s < LOG_SERIES_BELOW)
    {
        *g = 1.0 + s * (1.0 / 3.0 + s * (1.0 / 5.0 + s * (1.0 / 7.0 + s / 9.0)));
        *b = -(2.0 / 3.0 + s * (4.0 / 5.0 + s * (6.0 / 7.0 + s * (8.0 / 9.0 + s * (10.0 / 11.0))))) / (m * m * m);
        *a = *b * r2;
    }
    else
    {
        const double root = sqrt(s);
        *g = atanh(root) / root;
        *a = *g / m - m / det;
        *b = *a / r2;
    }
}

/* Cells per batch, for the Python side that lays out the records. */
int native_lanes(void) { return LANES; }

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
void subtract_internal_forces(int64_t n_cells, int n_points, int law, const int32_t *nodes,
                              const double *records, const double *u, const double *v, double *force,
                              double *damping)
{
    const int64_t fields = (int64_t)n_points * 13 + 10;
    const int64_t n_batches = (n_cells + LANES - 1) / LANES;
    for (int64_t b = 0; b < n_batches; ++b)
    {
        const int32_t *cells = nodes + 6 * LANES * b;
        const vd *data = (const vd *)(records + fields * LANES * b);
        const vd *C = data + 13 * n_points;
        const vd viscosity = C[9];
        vd ux[6], uy[6], fx[6], fy[6], vx[6], vy[6], dx[6], dy[6];
        for (int a = 0; a < 6; ++a)
        {
            const int64_t n0 = 2 * (int64_t)cells[a], n1 = 2 * (int64_t)cells[6 + a];
            const int64_t n2 = 2 * (int64_t)cells[12 + a], n3 = 2 * (int64_t)cells[18 + a];
            ux[a] = (vd){u[n0], u[n1], u[n2], u[n3]};
            uy[a] = (vd){u[n0 + 1], u[n1 + 1], u[n2 + 1], u[n3 + 1]};
            fx[a] = (vd){0};
            fy[a] = (vd){0};
            if (v)
            {
                vx[a] = (vd){v[n0], v[n1], v[n2], v[n3]};
                vy[a] = (vd){v[n0 + 1], v[n1 + 1], v[n2 + 1], v[n3 + 1]};
                dx[a] = (vd){0};
                dy[a] = (vd){0};
            }
        }
        for (int q = 0; q < n_points; ++q)
        {
            const vd *G = data + 13 * q;
            /* H = ∇u: H_iJ = Σ_a u_a,i G_a,J */
            vd H00 = {0}, H01 = {0}, H10 = {0}, H11 = {0};
            for (int a = 0; a < 6; ++a)
            {
                H00 += ux[a] * G[2 * a];
                H01 += ux[a] * G[2 * a + 1];
                H10 += uy[a] * G[2 * a];
                H11 += uy[a] * G[2 * a + 1];
            }
            vd P00, P01, P10, P11;
            if (law == LAW_LINEAR)
            {
                const vd e0 = H00, e1 = H11, e2 = H01 + H10;
                const vd s0 = C[0] * e0 + C[1] * e1 + C[2] * e2;
                const vd s1 = C[3] * e0 + C[4] * e1 + C[5] * e2;
                const vd s2 = C[6] * e0 + C[7] * e1 + C[8] * e2;
                P00 = s0;
                P01 = s2;
                P10 = s2;
                P11 = s1;
            }
            else if (law == LAW_HENCKY)
            {
                /* S = D ln(C)[T] with T = C : H (Voigt), H = ½ ln C (hencky_coefficients) */
                const vd F00 = 1.0 + H00, F01 = H01, F10 = H10, F11 = 1.0 + H11;
                const vd C00 = F00 * F00 + F10 * F10, C11 = F01 * F01 + F11 * F11, C01 = F00 * F01 + F10 * F11;
                const vd m = 0.5 * (C00 + C11), d0 = 0.5 * (C00 - C11);
                const vd r2 = d0 * d0 + C01 * C01, det = C00 * C11 - C01 * C01;
                vd half_log_det, g, a, b;
                for (int l = 0; l < LANES; ++l)
                {
                    double hl, gl, al, bl;
                    hencky_coefficients(m[l], r2[l], det[l], &hl, &gl, &al, &bl);
                    half_log_det[l] = hl;
                    g[l] = gl;
                    a[l] = al;
                    b[l] = bl;
                }
                const vd shear = 0.5 * g / m; /* H = ½ ln C: H00 = ¼ ln det + shear d0, H01 = shear C01 */
                const vd h0 = 0.5 * half_log_det + shear * d0, h1 = 0.5 * half_log_det - shear * d0;
                const vd h2 = 2.0 * shear * C01;
                const vd T00 = C[0] * h0 + C[1] * h1 + C[2] * h2;
                const vd T11 = C[3] * h0 + C[4] * h1 + C[5] * h2;
                const vd T01 = C[6] * h0 + C[7] * h1 + C[8] * h2;
                const vd trace = T00 + T11, TD = (T00 - T11) * d0 + 2.0 * T01 * C01;
                const vd q = m / det, half_inverse_det = 0.5 / det;
                const vd S0 = q * T00 - (trace * d0 + TD) * half_inverse_det + a * (T00 - 0.5 * trace) - 0.5 * b * TD * d0;
                const vd S1 = q * T11 - (TD - trace * d0) * half_inverse_det + a * (T11 - 0.5 * trace) + 0.5 * b * TD * d0;
                const vd S2 = q * T01 - trace * C01 * half_inverse_det + a * T01 - 0.5 * b * TD * C01;
                P00 = F00 * S0 + F01 * S2;
                P01 = F00 * S2 + F01 * S1;
                P10 = F10 * S0 + F11 * S2;
                P11 = F10 * S2 + F11 * S1;
            }
            else /* LAW_SVK */
            {
                const vd F00 = 1.0 + H00, F01 = H01, F10 = H10, F11 = 1.0 + H11;
                const vd E0 = 0.5 * (F00 * F00 + F10 * F10 - 1.0);
                const vd E1 = 0.5 * (F01 * F01 + F11 * F11 - 1.0);
                const vd E2 = F00 * F01 + F10 * F11;
                const vd S0 = C[0] * E0 + C[1] * E1 + C[2] * E2;
                const vd S1 = C[3] * E0 + C[4] * E1 + C[5] * E2;
                const vd S2 = C[6] * E0 + C[7] * E1 + C[8] * E2;
                P00 = F00 * S0 + F01 * S2;
                P01 = F00 * S2 + F01 * S1;
                P10 = F10 * S0 + F11 * S2;
                P11 = F10 * S2 + F11 * S1;
            }
            const vd w = G[12];
            P00 *= w;
            P01 *= w;
            P10 *= w;
            P11 *= w;
            for (int a = 0; a < 6; ++a)
            {
                fx[a] += P00 * G[2 * a] + P01 * G[2 * a + 1];
                fy[a] += P10 * G[2 * a] + P11 * G[2 * a + 1];
            }
            if (v)
            {
                vd divergence = {0};
                for (int a = 0; a < 6; ++a)
                    divergence += vx[a] * G[2 * a] + vy[a] * G[2 * a + 1];
                const vd s = w * viscosity * divergence;
                for (int a = 0; a < 6; ++a)
                {
                    dx[a] += s * G[2 * a];
                    dy[a] += s * G[2 * a + 1];
                }
            }
        }
        const int64_t remaining = n_cells - LANES * b;
        const int lanes = remaining < LANES ? (int)remaining : LANES;
        for (int l = 0; l < lanes; ++l)
            for (int a = 0; a < 6; ++a)
            {
                force[2 * (int64_t)cells[6 * l + a]] -= fx[a][l];
                force[2 * (int64_t)cells[6 * l + a] + 1] -= fy[a][l];
            }
        if (v)
            for (int l = 0; l < lanes; ++l)
                for (int a = 0; a < 6; ++a)
                {
                    const int64_t dof = 2 * (int64_t)cells[6 * l + a];
                    force[dof] -= dx[a][l];
                    force[dof + 1] -= dy[a][l];
                    damping[dof] += dx[a][l];
                    damping[dof + 1] += dy[a][l];
                }
    }
}

/* The inversion barrier of materials.py over a set of (watched) cells:
 *
 *   f_a,i = Σ_q w_q P_iJ G_q,a,J,   P = κ ln(J/J₀) F⁻ᵀ  for J = det F < J₀,  0 otherwise,
 *
 * subtracted from `force`. Records per batch as above but with n_points × [G, w] and then κ
 * (13 n_points + 1 fields); the rule is the barrier's own (degree 4 by default). A cell with
 * J ≤ 0 gets NaN or ±Inf, as the UFL form does (the health check then stops the run).
 *
 * The gather, the gradient and the scatter repeat those of the kernel above on purpose: with them
 * in shared always-inline helpers (vectors passed as arrays) GCC 12 made the internal-force
 * kernel about twice as slow (measured on the 52k-element benchmark section).
 */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
void subtract_barrier_forces(int64_t n_cells, int n_points, double j0, const int32_t *nodes,
                             const double *records, const double *u, double *force)
{
    const int64_t fields = (int64_t)n_points * 13 + 1;
    const int64_t n_batches = (n_cells + LANES - 1) / LANES;
    for (int64_t b = 0; b < n_batches; ++b)
    {
        const int32_t *cells = nodes + 6 * LANES * b;
        const vd *data = (const vd *)(records + fields * LANES * b);
        const vd kappa = data[13 * n_points];
        vd ux[6], uy[6], fx[6], fy[6];
        for (int a = 0; a < 6; ++a)
        {
            const int64_t n0 = 2 * (int64_t)cells[a], n1 = 2 * (int64_t)cells[6 + a];
            const int64_t n2 = 2 * (int64_t)cells[12 + a], n3 = 2 * (int64_t)cells[18 + a];
            ux[a] = (vd){u[n0], u[n1], u[n2], u[n3]};
            uy[a] = (vd){u[n0 + 1], u[n1 + 1], u[n2 + 1], u[n3 + 1]};
            fx[a] = (vd){0};
            fy[a] = (vd){0};
        }
        for (int q = 0; q < n_points; ++q)
        {
            const vd *G = data + 13 * q;
            vd H00 = {0}, H01 = {0}, H10 = {0}, H11 = {0};
            for (int a = 0; a < 6; ++a)
            {
                H00 += ux[a] * G[2 * a];
                H01 += ux[a] * G[2 * a + 1];
                H10 += uy[a] * G[2 * a];
                H11 += uy[a] * G[2 * a + 1];
            }
            const vd F00 = 1.0 + H00, F01 = H01, F10 = H10, F11 = 1.0 + H11;
            const vd J = F00 * F11 - F01 * F10;
            /* c = κ ln(J/J₀) / J where the barrier acts; P = c · cof F = κ ln(J/J₀) F⁻ᵀ */
            vd c = {0};
            int active = 0;
            for (int l = 0; l < LANES; ++l)
                if (!(J[l] >= j0)) /* J < J₀, and NaN too */
                {
                    c[l] = kappa[l] * log(J[l] / j0) / J[l];
                    active = 1;
                }
            if (!active)
                continue;
            const vd w = G[12] * c;
            const vd P00 = w * F11, P01 = -w * F10, P10 = -w * F01, P11 = w * F00;
            for (int a = 0; a < 6; ++a)
            {
                fx[a] += P00 * G[2 * a] + P01 * G[2 * a + 1];
                fy[a] += P10 * G[2 * a] + P11 * G[2 * a + 1];
            }
        }
        const int64_t remaining = n_cells - LANES * b;
        const int lanes = remaining < LANES ? (int)remaining : LANES;
        for (int l = 0; l < lanes; ++l)
            for (int a = 0; a < 6; ++a)
            {
                force[2 * (int64_t)cells[6 * l + a]] -= fx[a][l];
                force[2 * (int64_t)cells[6 * l + a] + 1] -= fy[a][l];
            }
    }
}

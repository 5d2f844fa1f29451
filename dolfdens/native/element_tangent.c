/* The element estimate of the stable increment from the current tangent (element_tangent.py):
 *
 *   element_stiffness_add      K_e += sum_q w_q B_q^T A_q B_q for n cells of the P2 triangle,
 *                              B[(i, J), (a, k)] = delta_ik dN_a/dX_J, dofs [u0x, u0y, u1x, ...];
 *   largest_scaled_eigenvalue  lambda_max of D (K + K^T)/2 D, D = diag(1/sqrt(m_dof)), by Householder
 *                              reduction to tridiagonal form and bisection on its Sturm sequence;
 *   cauchy_green_drift         C = F^T F at q points of n cells, F = I + sum_a u_a (x) dN_a/dX, and
 *                              each cell's largest relative change max |mu - 1| over the eigenvalues
 *                              mu of C_before^-1 C (NaN if any point's C or C_before has a NaN).
 *
 * The bisection starts from [max_i M_ii, Gershgorin's bound] (lambda_max is at least every diagonal
 * entry) and returns the upper end of a bracket narrower than RELATIVE_WIDTH x lambda_max, so the
 * value is never below the largest eigenvalue of the reduced matrix: the increment it gives errs on
 * the safe side. A NaN anywhere in a cell's matrix gives NaN for that cell.
 *
 * Arrays (row-major, contiguous): gradients (n, q, 6, 2) dN_a/dX_J; weights (n, q); elasticity
 * (n, q, 16) A_iJkL with index ((i*2 + J)*2 + k)*2 + L; stiffness (n, 12, 12); inverse_sqrt_mass
 * (n, 12); largest (n); displacement (n, 6, 2) the cells' nodal displacements; before and after
 * (n, q, 3) as [C11, C22, C12]; drift (n). */
#include <math.h>
#include <stdint.h>
#include <float.h>

#include "element_tangent.h"

#define DOFS 12
/* width of the final bracket relative to lambda_max: the estimate's own margins are percent-level */
#define RELATIVE_WIDTH 1e-12

void element_stiffness_add(int64_t n, int64_t q, const double *gradients, const double *weights,
                           const double *elasticity, double *stiffness)
{
    for (int64_t c = 0; c < n; ++c) {
        double *K = stiffness + c * DOFS * DOFS;
        for (int64_t p = 0; p < q; ++p) {
            const double *G = gradients + (c * q + p) * 12;   /* G[a*2 + J] */
            const double *A = elasticity + (c * q + p) * 16;  /* A[((i*2 + J)*2 + k)*2 + L] */
            const double w = weights[c * q + p];
            /* T[(i, J), (b, k)] = sum_L A_iJkL G_bL, then K[(a, i), (b, k)] += w sum_J G_aJ T[(i, J), (b, k)] */
            double T[4][DOFS];
            for (int iJ = 0; iJ < 4; ++iJ)
                for (int b = 0; b < 6; ++b)
                    for (int k = 0; k < 2; ++k)
                        T[iJ][b * 2 + k] = A[(iJ * 2 + k) * 2 + 0] * G[b * 2 + 0] + A[(iJ * 2 + k) * 2 + 1] * G[b * 2 + 1];
            for (int a = 0; a < 6; ++a)
                for (int i = 0; i < 2; ++i) {
                    double *row = K + (a * 2 + i) * DOFS;
                    const double g0 = w * G[a * 2 + 0], g1 = w * G[a * 2 + 1];
                    for (int bk = 0; bk < DOFS; ++bk)
                        row[bk] += g0 * T[i * 2 + 0][bk] + g1 * T[i * 2 + 1][bk];
                }
        }
    }
}

/* eigenvalues of the symmetric tridiagonal (d, e) below x */
static int below(const double *d, const double *e, double x)
{
    int count = 0;
    double pivot = d[0] - x;
    for (int i = 0;; ++i) {
        if (pivot == 0.0)
            pivot = -DBL_EPSILON * (fabs(d[i]) + fabs(x) + DBL_MIN);
        if (pivot < 0.0)
            ++count;
        if (i == DOFS - 1)
            return count;
        pivot = d[i + 1] - x - e[i] * e[i] / pivot;
    }
}

static double largest_of_symmetric(double M[DOFS][DOFS])
{
    /* Householder: M <- H M H column by column, leaving the tridiagonal (d, e) */
    double d[DOFS], e[DOFS - 1];
    for (int k = 0; k < DOFS - 2; ++k) {
        double v[DOFS], p[DOFS], norm2 = 0.0;
        for (int i = k + 1; i < DOFS; ++i)
            norm2 += M[i][k] * M[i][k];
        const double norm = sqrt(norm2);
        if (norm == 0.0) {
            e[k] = 0.0;
            continue;
        }
        const double alpha = M[k + 1][k] > 0.0 ? -norm : norm;
        double vv = 0.0;
        for (int i = k + 1; i < DOFS; ++i)
            v[i] = M[i][k];
        v[k + 1] -= alpha;
        for (int i = k + 1; i < DOFS; ++i)
            vv += v[i] * v[i];
        const double beta = 2.0 / vv;
        double vp = 0.0;
        for (int i = k + 1; i < DOFS; ++i) {
            double s = 0.0;
            for (int j = k + 1; j < DOFS; ++j)
                s += M[i][j] * v[j];
            p[i] = beta * s;
            vp += v[i] * p[i];
        }
        const double half = 0.5 * beta * vp;
        for (int i = k + 1; i < DOFS; ++i)
            p[i] -= half * v[i];  /* w = p - K v */
        for (int i = k + 1; i < DOFS; ++i)
            for (int j = k + 1; j < DOFS; ++j)
                M[i][j] -= v[i] * p[j] + p[i] * v[j];
        e[k] = alpha;
    }
    e[DOFS - 2] = M[DOFS - 1][DOFS - 2];
    for (int i = 0; i < DOFS; ++i)
        d[i] = M[i][i];
    /* bracket [largest diagonal entry, Gershgorin], then bisection for where all eigenvalues lie below */
    double low = -INFINITY, high = -INFINITY;
    for (int i = 0; i < DOFS; ++i) {
        const double radius = (i > 0 ? fabs(e[i - 1]) : 0.0) + (i < DOFS - 1 ? fabs(e[i]) : 0.0);
        if (d[i] > low) low = d[i];
        if (d[i] + radius > high) high = d[i] + radius;
    }
    if (!(isfinite(low) && isfinite(high)))
        return NAN;
    const double scale = fmax(fabs(low), fabs(high));
    high += 4.0 * DBL_EPSILON * scale + DBL_MIN;  /* strictly above every eigenvalue */
    low -= 4.0 * DBL_EPSILON * scale;             /* and at or below the largest */
    for (int iteration = 0; iteration < 200 && high - low > RELATIVE_WIDTH * fmax(fabs(low), fabs(high)); ++iteration) {
        const double middle = 0.5 * (low + high);
        if (middle <= low || middle >= high)
            break;
        if (below(d, e, middle) == DOFS)
            high = middle;
        else
            low = middle;
    }
    return high;
}

void largest_scaled_eigenvalue(int64_t n, const double *stiffness, const double *inverse_sqrt_mass,
                               double *largest)
{
    for (int64_t c = 0; c < n; ++c) {
        const double *K = stiffness + c * DOFS * DOFS;
        const double *s = inverse_sqrt_mass + c * DOFS;
        double M[DOFS][DOFS];
        int finite = 1;
        for (int i = 0; i < DOFS; ++i)
            for (int j = 0; j < DOFS; ++j) {
                M[i][j] = 0.5 * (K[i * DOFS + j] + K[j * DOFS + i]) * s[i] * s[j];
                finite &= isfinite(M[i][j]) != 0;
            }
        largest[c] = finite ? largest_of_symmetric(M) : NAN;
    }
}

void cauchy_green_drift(int64_t n, int64_t q, const double *gradients, const double *displacement,
                        const double *before, double *after, double *drift)
{
    for (int64_t c = 0; c < n; ++c) {
        const double *u = displacement + c * 12;
        double largest = 0.0;
        int has_nan = 0;
        for (int64_t p = 0; p < q; ++p) {
            const double *G = gradients + (c * q + p) * 12;
            double F00 = 1.0, F01 = 0.0, F10 = 0.0, F11 = 1.0;
            for (int a = 0; a < 6; ++a) {
                F00 += u[a * 2 + 0] * G[a * 2 + 0];
                F01 += u[a * 2 + 0] * G[a * 2 + 1];
                F10 += u[a * 2 + 1] * G[a * 2 + 0];
                F11 += u[a * 2 + 1] * G[a * 2 + 1];
            }
            double *C = after + (c * q + p) * 3;
            C[0] = F00 * F00 + F10 * F10;
            C[1] = F01 * F01 + F11 * F11;
            C[2] = F00 * F01 + F10 * F11;
            /* eigenvalues of C_before^-1 C: M = [[b, -c], [-c, a]] [[C0, C2], [C2, C1]] / det C_before */
            const double *B = before + (c * q + p) * 3;
            const double det_before = B[0] * B[1] - B[2] * B[2];
            const double half = 0.5 * (B[1] * C[0] - 2.0 * B[2] * C[2] + B[0] * C[1]) / det_before;
            const double det = (C[0] * C[1] - C[2] * C[2]) / det_before;
            const double discriminant = half * half - det;
            const double root = discriminant > 0.0 ? sqrt(discriminant) : 0.0;
            const double change = fmax(fabs(half + root - 1.0), fabs(half - root - 1.0));
            if (isnan(change) || isnan(discriminant))
                has_nan = 1;
            else if (change > largest)
                largest = change;
        }
        drift[c] = has_nan ? NAN : largest;
    }
}

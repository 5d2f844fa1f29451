/* The element estimate of the stable increment from the current tangent (element_tangent.py):
 *
 *   element_stiffness_add      K_e += sum_q w_q B_q^T A_q B_q for n cells of the P2 triangle,
 *                              B[(i, J), (a, k)] = delta_ik dN_a/dX_J, dofs [u0x, u0y, u1x, ...];
 *   largest_scaled_eigenvalue  lambda_max of D (K + K^T)/2 D, D = diag(1/sqrt(m_dof)), by Householder
 *                              reduction to tridiagonal form and bisection on its Sturm sequence.
 *
 * The bisection starts from [max_i M_ii, Gershgorin's bound] (lambda_max is at least every diagonal
 * entry) and returns the upper end of a bracket narrower than RELATIVE_WIDTH x lambda_max, so the
 * value is never below the largest eigenvalue of the reduced matrix: the increment it gives errs on
 * the safe side. A NaN anywhere in a cell's matrix gives NaN for that cell.
 *
 * Arrays (row-major, contiguous): gradients (n, q, 6, 2) dN_a/dX_J; weights (n, q); elasticity
 * (n, q, 16) A_iJkL with index ((i*2 + J)*2 + k)*2 + L; stiffness (n, 12, 12); inverse_sqrt_mass
 * (n, 12); largest (n). */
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

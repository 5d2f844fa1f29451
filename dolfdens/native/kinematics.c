/* The deformation of the P2 triangle at given points (kinematics.py), from the nodal displacements:
 *
 *   deformation_jacobians  det F at q points of n cells, F = I + sum_a u_a (x) dN_a/dX;
 *   cauchy_green_drift     C = F^T F at q points of n cells and each cell's largest relative change
 *                          max |mu - 1| over the eigenvalues mu of C_before^-1 C (NaN if a point's
 *                          C or C_before has a NaN).
 *
 * Arrays (row-major, contiguous): gradients (n, stride, 6, 2) dN_a/dX_J in the reference
 * configuration, of which the first q points of each cell are read (stride = q for
 * deformation_jacobians; the health checks' points hold the tangents' points first and the nodes
 * after them, so one array serves both); displacement (n, 6, 2) the cells' nodal displacements;
 * jacobians (n, q); before and after (n, q, 3) as [C11, C22, C12]; drift (n). */
#include <math.h>
#include <stdint.h>

#include "kinematics.h"

/* F at one point: [F00, F01, F10, F11] */
static void deformation_gradient(const double *G, const double *u, double *F)
{
    F[0] = 1.0; F[1] = 0.0; F[2] = 0.0; F[3] = 1.0;
    for (int a = 0; a < 6; ++a) {
        F[0] += u[a * 2 + 0] * G[a * 2 + 0];
        F[1] += u[a * 2 + 0] * G[a * 2 + 1];
        F[2] += u[a * 2 + 1] * G[a * 2 + 0];
        F[3] += u[a * 2 + 1] * G[a * 2 + 1];
    }
}

void deformation_jacobians(int64_t n, int64_t q, const double *gradients, const double *displacement,
                           double *jacobians)
{
    for (int64_t c = 0; c < n; ++c)
        for (int64_t p = 0; p < q; ++p) {
            double F[4];
            deformation_gradient(gradients + (c * q + p) * 12, displacement + c * 12, F);
            jacobians[c * q + p] = F[0] * F[3] - F[1] * F[2];
        }
}

void cauchy_green_drift(int64_t n, int64_t q, int64_t stride, const double *gradients, const double *displacement,
                        const double *before, double *after, double *drift)
{
    for (int64_t c = 0; c < n; ++c) {
        const double *u = displacement + c * 12;
        double largest = 0.0;
        int has_nan = 0;
        for (int64_t p = 0; p < q; ++p) {
            double F[4];
            deformation_gradient(gradients + (c * stride + p) * 12, u, F);
            double *C = after + (c * q + p) * 3;
            C[0] = F[0] * F[0] + F[2] * F[2];
            C[1] = F[1] * F[1] + F[3] * F[3];
            C[2] = F[0] * F[1] + F[2] * F[3];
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

/* Declarations of kinematics.c: read by the C compiler (the source includes this file)
 * and by cffi, which builds the Python binding from the same text. */

void deformation_jacobians(int64_t n, int64_t q, const double *gradients, const double *displacement,
                           double *jacobians);

void cauchy_green_drift(int64_t n, int64_t q, int64_t stride, const double *gradients, const double *displacement,
                        const double *before, double *after, double *drift);

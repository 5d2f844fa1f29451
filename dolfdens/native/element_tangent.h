/* Declarations of element_tangent.c: read by the C compiler (the source includes this file)
 * and by cffi, which builds the Python binding from the same text. */

void element_stiffness_add(int64_t n, int64_t q, const double *gradients, const double *weights,
                           const double *elasticity, double *stiffness);

void largest_scaled_eigenvalue(int64_t n, const double *stiffness, const double *inverse_sqrt_mass,
                               double *largest);

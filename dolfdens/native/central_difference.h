/* Declarations of central_difference.c: read by the C compiler (the source includes this file)
 * and by cffi, which builds the Python binding from the same text. */

void velocity_update(int64_t n, const double *force, const double *inverse_mass, double half_increment,
                     double *velocity, double *velocity_mid);

void position_update(int64_t n, const double *velocity, double increment, double *displacement);

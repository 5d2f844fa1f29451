/* Declarations of internal_force.c: read by the C compiler (the source includes this file) and by
 * cffi, which builds the Python binding from the same text — the one place they are written. */

/* The laws of the internal-force kernel (the `law` argument). */
enum internal_force_law { LAW_LINEAR = 0, LAW_SVK = 1, LAW_HENCKY = 2 };

/* Cells per batch of the record layout. */
int native_lanes(void);

void subtract_internal_forces(int64_t n_cells, int n_points, int law, const int32_t *nodes,
                              const double *records, const double *u, const double *v, double *force,
                              double *damping);

void subtract_barrier_forces(int64_t n_cells, int n_points, double j0, const int32_t *nodes,
                             const double *records, const double *u, double *force);

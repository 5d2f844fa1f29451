/* Declarations of self_contact.c: read by the C compiler (the source includes this file) and by
 * cffi, which builds the Python binding from the same text. */

int64_t self_contact_forces(int64_t n_pairs, const int64_t *pair_nodes, const int64_t *pair_segments,
                            const int64_t *segments, const int64_t *segment_next, const int64_t *segment_previous,
                            const double *positions, const double *penalty,
                            const double *depth, const int64_t *node_faces, const double *node_face_xi,
                            double facing_cosine, double end_tolerance, int iterations,
                            const double *engaged_in, const double *engagement_step, const double *retreat_factor,
                            const double *displacement, const double *damping, double inverse_dt, double *forces,
                            double *engaged_out, int64_t *active_nodes, double *active_gaps, double *energy,
                            int64_t *n_engaging);

int64_t self_contact_pairs(int64_t n_slaves, const int64_t *slaves, const double *positions, const double *reference,
                           const int64_t *segments, const double *centres, double radius, double x0, double y0,
                           double cell, int64_t nx, int64_t ny, const int64_t *cell_start,
                           const int64_t *cell_segments, const int64_t *loop, const int64_t *loop_position,
                           const int64_t *loop_length, double exclusion, const double *thickness, int iterations,
                           double end_tolerance, int64_t capacity, int64_t *pair_nodes, int64_t *pair_segments);

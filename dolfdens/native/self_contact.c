/* Node-to-segment penalty self-contact over quadratic segments: the per-step work of
 * dolfdens.contact.penalty.SelfContact.compute in one pass over the candidate pairs.
 *
 * For each (slave node, segment) candidate: the closest point on the quadratic segment by
 * Newton's method from the chord projection (as dolfdens.contact.projection.project), the signed
 * gap along the outward normal, and the conditions of a contact — the closest point within the
 * segment (or, behind the corner it makes with its neighbour, in the wedge where the corner vertex
 * is the closest point: see corner()), the node behind it but less than the penetration depth, and the surfaces facing each
 * other (some own segment of the slave with a normal whose cosine with the master's is below
 * facing_cosine). Of a slave's valid masters the one with the least penetration acts. With
 * a = -(Δx_slave - Σ N_j Δx_j) · n the slave's approach to its master point since the last call
 * (Δx: each node's displacement since then), the depth the force acts on,
 * d = max(min(-g, engaged_in + engagement_step + 2 max(a, 0) + retreat_factor min(a, 0)), 0), grows
 * by no more than the approach allows and the slave's engagement_step (the caller's per-node growth
 * for this call: 1 % of the wall, or 0 for a hold caught deep) and gives back retreat_factor times
 * a retreat (2 for a hold caught deep, which then follows the node both ways; 0 otherwise); it is
 * written to engaged_out (for slaves without contact the caller has filled in their fading hold).
 * The normal force
 * max(k d + c a / Δt, 0) n — the penalty and the contact damping c (µN·s/µm) against the normal
 * relative velocity, never pulling — goes to the slave and, weighted by the segment's shape
 * functions, with the opposite sign to the segment's nodes. Pairs must come grouped by slave (all
 * pairs of a slave consecutive), as the search lists them. Units: µm, µN/µm, µN, pJ, s.
 *
 * Arithmetic in the order of the numpy reference, so the two agree to round-off; a NaN position
 * makes its pairs invalid (comparisons with NaN are false), as there. */
#include <math.h>
#include <stdint.h>

#include "self_contact.h"

static inline double clip(double value, double low, double high)
{
    /* written with comparisons so that NaN stays NaN (fmin/fmax would drop it) */
    return value < low ? low : (value > high ? high : value);
}

/* x(xi) and dx/dxi of the segment (A, B, M) */
static inline void segment_point(const double *A, const double *B, const double *M, double xi, double *x,
                                 double *dx)
{
    const double wa = 0.5 * xi * (xi - 1.0), wb = 0.5 * xi * (xi + 1.0), wm = 1.0 - xi * xi;
    for (int c = 0; c < 2; ++c) {
        x[c] = A[c] * wa + B[c] * wb + M[c] * wm;
        dx[c] = A[c] * (xi - 0.5) + B[c] * (xi + 0.5) - 2.0 * M[c] * xi;
    }
}

static inline void unit_normal(const double *dx, double *normal)
{
    double length = sqrt(dx[0] * dx[0] + dx[1] * dx[1]);
    if (!(length > 1e-300))
        length = length != length ? length : 1e-300; /* keep NaN, floor zero */
    normal[0] = dx[1] / length;
    normal[1] = -dx[0] / length;
}

/* closest point of p on the segment: xi (clamped to [-1, 1]), normal, gap; returns whether the
 * unclamped xi lies within the segment up to end_tolerance */
static int project(const double *p, const double *A, const double *B, const double *M, int iterations,
                   double end_tolerance, double *xi_out, double *normal, double *gap)
{
    const double chord[2] = {B[0] - A[0], B[1] - A[1]};
    double chord2 = chord[0] * chord[0] + chord[1] * chord[1];
    if (!(chord2 > 1e-300))
        chord2 = chord2 != chord2 ? chord2 : 1e-300;
    double xi = 2.0 * ((p[0] - A[0]) * chord[0] + (p[1] - A[1]) * chord[1]) / chord2 - 1.0;
    xi = clip(xi, -1.5, 1.5);
    const double curvature[2] = {A[0] + B[0] - 2.0 * M[0], A[1] + B[1] - 2.0 * M[1]};
    double x[2], dx[2];
    for (int k = 0; k < iterations; ++k) {
        segment_point(A, B, M, xi, x, dx);
        const double r[2] = {x[0] - p[0], x[1] - p[1]};
        const double g1 = r[0] * dx[0] + r[1] * dx[1];
        const double g2 = (dx[0] * dx[0] + dx[1] * dx[1]) + (r[0] * curvature[0] + r[1] * curvature[1]);
        const double step = g2 > 1e-300 ? g1 / g2 : 0.0;
        xi = clip(xi - step, -1.5, 1.5);
    }
    const int inside = fabs(xi) <= 1.0 + end_tolerance;
    xi = clip(xi, -1.0, 1.0);
    segment_point(A, B, M, xi, x, dx);
    unit_normal(dx, normal);
    *gap = (p[0] - x[0]) * normal[0] + (p[1] - x[1]) * normal[1];
    *xi_out = xi;
    return inside;
}

/* whether one of the slave's own segments faces the master (normal cosine below the limit) */
static int facing(int64_t slave, const double *master_normal, const int64_t *segments, const double *positions,
                  const int64_t *node_faces, const double *node_face_xi, double facing_cosine)
{
    double smallest = INFINITY;
    for (int f = 0; f < 2; ++f) {
        const int64_t *s = segments + 3 * node_faces[2 * slave + f];
        double x[2], dx[2], normal[2];
        segment_point(positions + 2 * s[0], positions + 2 * s[1], positions + 2 * s[2], node_face_xi[2 * slave + f],
                      x, dx);
        unit_normal(dx, normal);
        const double cosine = normal[0] * master_normal[0] + normal[1] * master_normal[1];
        if (cosine != cosine)
            return 0; /* a NaN neighbour: no contact (numpy's min propagates the NaN) */
        if (cosine < smallest)
            smallest = cosine;
    }
    return smallest < facing_cosine;
}

/* Contact with the corner at the end of `segment` where the closest point is clamped (xi = +1: B,
 * -1: A), for a point behind the segment there: in the wedge behind both this segment and its
 * neighbour at that end and beyond both ends, the closest point is the vertex V; the normal
 * becomes (V - p)/|V - p| and the gap -|p - V| (as dolfdens.contact.projection.corner_projection).
 * Returns whether it is such a contact, less deep than both segments' penetration depth. */
static int corner(const double *p, int64_t segment, double xi, const int64_t *segments, const double *positions,
                  const int64_t *segment_next, const int64_t *segment_previous, const double *depth,
                  double *normal, double *gap)
{
    if (!(*gap < 0.0))
        return 0;
    const int end_b = xi > 0.0;
    const int64_t neighbour = end_b ? segment_next[segment] : segment_previous[segment];
    if (neighbour < 0)
        return 0;
    const int64_t *s = segments + 3 * segment;
    const double *vertex = positions + 2 * (end_b ? s[1] : s[0]);
    const int64_t *o = segments + 3 * neighbour;
    double x[2], dx[2], other[2];
    segment_point(positions + 2 * o[0], positions + 2 * o[1], positions + 2 * o[2], end_b ? -1.0 : 1.0, x, dx);
    unit_normal(dx, other);
    const double d[2] = {p[0] - vertex[0], p[1] - vertex[1]};
    const double along_end = -d[0] * normal[1] + d[1] * normal[0];
    const double along_other = -d[0] * other[1] + d[1] * other[0];
    const double end = end_b ? 1.0 : -1.0;
    if (!((d[0] * normal[0] + d[1] * normal[1] < 0.0) && (d[0] * other[0] + d[1] * other[1] < 0.0)
          && end * along_end > 0.0 && end * along_other < 0.0))
        return 0;
    const double distance = sqrt(d[0] * d[0] + d[1] * d[1]);
    const double limit = depth[segment] < depth[neighbour] ? depth[segment] : depth[neighbour];
    if (!(-distance > -limit))
        return 0;
    const double scale = distance > 1e-300 ? distance : 1e-300;
    normal[0] = -d[0] / scale;
    normal[1] = -d[1] / scale;
    *gap = -distance;
    return 1;
}

int64_t self_contact_forces(int64_t n_pairs, const int64_t *pair_nodes, const int64_t *pair_segments,
                            const int64_t *segments, const int64_t *segment_next, const int64_t *segment_previous,
                            const double *positions, const double *penalty,
                            const double *depth, const int64_t *node_faces, const double *node_face_xi,
                            double facing_cosine, double end_tolerance, int iterations,
                            const double *engaged_in, const double *engagement_step, const double *retreat_factor,
                            const double *displacement, const double *damping, double inverse_dt, double *forces,
                            double *engaged_out, int64_t *active_nodes, double *active_gaps, double *energy,
                            int64_t *n_engaging)
{
    int64_t n_active = 0, n_limited = 0;
    double stored = 0.0;
    int64_t k = 0;
    while (k < n_pairs) {
        const int64_t slave = pair_nodes[k];
        const double *p = positions + 2 * slave;
        int found = 0;
        double best_gap = 0.0, best_xi = 0.0, best_normal[2] = {0.0, 0.0};
        int64_t best_segment = -1;
        for (; k < n_pairs && pair_nodes[k] == slave; ++k) {
            const int64_t segment = pair_segments[k];
            const int64_t *s = segments + 3 * segment;
            double xi, normal[2], gap;
            const int inside = project(p, positions + 2 * s[0], positions + 2 * s[1], positions + 2 * s[2],
                                       iterations, end_tolerance, &xi, normal, &gap);
            if (inside) {
                if (!(gap < 0.0 && gap > -depth[segment]))
                    continue;
            } else if (!corner(p, segment, xi, segments, positions, segment_next, segment_previous, depth, normal,
                               &gap)) {
                continue;
            }
            if (!facing(slave, normal, segments, positions, node_faces, node_face_xi, facing_cosine))
                continue;
            if (!found || gap > best_gap) { /* the least penetration; the first of equals */
                found = 1;
                best_gap = gap;
                best_xi = xi;
                best_normal[0] = normal[0];
                best_normal[1] = normal[1];
                best_segment = segment;
            }
        }
        if (!found)
            continue;
        const double stiffness = penalty[slave];
        const int64_t *s = segments + 3 * best_segment;
        const double weights[3] = {0.5 * best_xi * (best_xi - 1.0), 0.5 * best_xi * (best_xi + 1.0),
                                   1.0 - best_xi * best_xi};
        double relative[2];
        for (int c = 0; c < 2; ++c)
            relative[c] = displacement[2 * slave + c] - (weights[0] * displacement[2 * s[0] + c]
                                                         + weights[1] * displacement[2 * s[1] + c]
                                                         + weights[2] * displacement[2 * s[2] + c]);
        const double approach = -(relative[0] * best_normal[0] + relative[1] * best_normal[1]);
        const double limit = engaged_in[slave] + engagement_step[slave] + 2.0 * (approach > 0.0 ? approach : 0.0)
                             + retreat_factor[slave] * (approach < 0.0 ? approach : 0.0);
        double held = -best_gap;
        if (held > limit) { /* written so that a NaN depth stays NaN, as numpy's minimum */
            held = limit;
            ++n_limited;
        }
        if (held < 0.0) /* a hold given back past nothing acts on nothing */
            held = 0.0;
        engaged_out[slave] = held;
        double magnitude = stiffness * held + damping[slave] * approach * inverse_dt;
        if (magnitude < 0.0) /* damping never pulls the surfaces together */
            magnitude = 0.0;
        const double force[2] = {magnitude * best_normal[0], magnitude * best_normal[1]};
        for (int c = 0; c < 2; ++c) {
            forces[2 * slave + c] += force[c];
            for (int j = 0; j < 3; ++j)
                forces[2 * s[j] + c] -= force[c] * weights[j];
        }
        stored += stiffness * held * held;
        active_nodes[n_active] = slave;
        active_gaps[n_active] = best_gap;
        ++n_active;
    }
    *energy = 0.5 * stored;
    *n_engaging = n_limited;
    return n_active;
}

/* The candidate pairs of a contact search: for each slave node, the segments whose centre lies
 * within radius of it, on a uniform grid of the segment centres (cells of at least radius, so the
 * 3 x 3 cells around a slave hold every such centre; cell_segments lists the segments cell by cell,
 * cell c's from cell_start[c] to cell_start[c + 1]). Of these it keeps, as
 * dolfdens.contact.penalty.SelfContact.search does:
 * - the segments farther than 2 exclusion half-segments from the node along their common loop
 *   (any segment of another loop), so a node is never in contact with its own neighbourhood;
 * - none that the node lies just behind in the reference configuration (its reference gap in
 *   (-2 thickness, 0), with the closest point within the segment or the segment within 4
 *   half-segments along the loop): such a node is on the other face of a thin strip of solid.
 * Pairs come grouped by slave in the order of slaves, each slave's segments ascending. Returns
 * the number of pairs; only the first capacity of them are written (call again with more room).
 * A NaN slave position finds no pairs. */
int64_t self_contact_pairs(int64_t n_slaves, const int64_t *slaves, const double *positions, const double *reference,
                           const int64_t *segments, const double *centres, double radius, double x0, double y0,
                           double cell, int64_t nx, int64_t ny, const int64_t *cell_start,
                           const int64_t *cell_segments, const int64_t *loop, const int64_t *loop_position,
                           const int64_t *loop_length, double exclusion, const double *thickness, int iterations,
                           double end_tolerance, int64_t capacity, int64_t *pair_nodes, int64_t *pair_segments)
{
    const double radius2 = radius * radius;
    int64_t count = 0;
    for (int64_t s = 0; s < n_slaves; ++s) {
        const int64_t node = slaves[s];
        const double px = positions[2 * node], py = positions[2 * node + 1];
        if (px != px || py != py)
            continue;
        /* the slave's cell, clamped just outside the grid (a slave farther out finds nothing) */
        const double fx = clip(floor((px - x0) / cell), -2.0, (double)nx + 1.0);
        const double fy = clip(floor((py - y0) / cell), -2.0, (double)ny + 1.0);
        const int64_t ix = (int64_t)fx, iy = (int64_t)fy;
        const int64_t first = count;
        for (int64_t jy = iy - 1; jy <= iy + 1; ++jy) {
            if (jy < 0 || jy >= ny)
                continue;
            for (int64_t jx = ix - 1; jx <= ix + 1; ++jx) {
                if (jx < 0 || jx >= nx)
                    continue;
                const int64_t c = jy * nx + jx;
                for (int64_t k = cell_start[c]; k < cell_start[c + 1]; ++k) {
                    const int64_t segment = cell_segments[k];
                    const double dx = centres[2 * segment] - px, dy = centres[2 * segment + 1] - py;
                    if (!(dx * dx + dy * dy <= radius2))
                        continue;
                    const int64_t *nodes = segments + 3 * segment;
                    double distance = INFINITY; /* along the loop, node to the segment's mid-side node */
                    if (loop[node] == loop[nodes[2]]) {
                        int64_t raw = loop_position[node] - loop_position[nodes[2]];
                        raw = raw < 0 ? -raw : raw;
                        const int64_t around = loop_length[loop[node]] - raw;
                        distance = (double)(raw < around ? raw : around);
                    }
                    if (!(distance > 2.0 * exclusion))
                        continue;
                    double xi, normal[2], gap;
                    const int inside = project(reference + 2 * node, reference + 2 * nodes[0],
                                               reference + 2 * nodes[1], reference + 2 * nodes[2], iterations,
                                               end_tolerance, &xi, normal, &gap);
                    if ((inside || distance <= 4.0) && gap < 0.0 && gap > -2.0 * thickness[segment])
                        continue;
                    if (count < capacity) { /* insert in ascending order among this slave's pairs */
                        int64_t j = count;
                        for (; j > first && pair_segments[j - 1] > segment; --j) {
                            pair_segments[j] = pair_segments[j - 1];
                            pair_nodes[j] = pair_nodes[j - 1];
                        }
                        pair_segments[j] = segment;
                        pair_nodes[j] = node;
                    }
                    ++count;
                }
            }
        }
    }
    return count;
}

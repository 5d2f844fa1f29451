/* The central-difference update of dolfdens.solvers.explicit, one pass over the arrays each.
 *
 * Element-wise the same operations, in the same order, as the numpy form of the stepper, so both
 * give the same bits (no fast-math, no contraction into FMA under -std=c99):
 *
 *   velocity_update:  v_mid = (f · m⁻¹) · h + v,   v ← (−v + v_mid) + v_mid     (h = Δt_n / 2)
 *   position_update:  u ← u + v · Δt
 *
 * The numpy form makes six and two passes over arrays that no longer fit the caches after the
 * force kernel; these make one each. Units: µm, s, µN, kg.
 */
#include <stdint.h>

#include "central_difference.h"

void velocity_update(int64_t n, const double *force, const double *inverse_mass, double half_increment,
                     double *velocity, double *velocity_mid)
{
    for (int64_t i = 0; i < n; ++i)
    {
        const double mid = force[i] * inverse_mass[i] * half_increment + velocity[i];
        velocity_mid[i] = mid;
        velocity[i] = (-velocity[i] + mid) + mid;
    }
}

void position_update(int64_t n, const double *velocity, double increment, double *displacement)
{
    for (int64_t i = 0; i < n; ++i)
        displacement[i] += velocity[i] * increment;
}

/* The convex hull of sorted points (opening.py): Andrew's monotone chain, as the Python loop it replaces, the
   turn computed with the same products and differences (compiled with -ffp-contract=off: the same rounding). */

#include <stdint.h>

#include "convex_hull.h"

/* The turn at b from a to c: > 0 counter-clockwise. */
static double turn(const double *xy, int64_t a, int64_t b, int64_t c)
{
    return (xy[2 * b] - xy[2 * a]) * (xy[2 * c + 1] - xy[2 * a + 1])
         - (xy[2 * b + 1] - xy[2 * a + 1]) * (xy[2 * c] - xy[2 * a]);
}

/* One chain over the points in the order of step (+1: lower, -1: upper): its vertices but the last into out,
   returns their number. */
static int64_t chain(int64_t n, const double *xy, int64_t step, int64_t *out)
{
    int64_t m = 0;
    for (int64_t k = 0; k < n; ++k) {
        int64_t p = step > 0 ? k : n - 1 - k;
        while (m >= 2 && turn(xy, out[m - 2], out[m - 1], p) <= 0)
            --m;
        out[m++] = p;
    }
    return m - 1;
}

int64_t monotone_chain(int64_t n, const double *xy, int64_t *hull, int64_t *work)
{
    int64_t lower = chain(n, xy, 1, hull);
    int64_t upper = chain(n, xy, -1, work);
    for (int64_t k = 0; k < upper; ++k)
        hull[lower + k] = work[k];
    return lower + upper;
}

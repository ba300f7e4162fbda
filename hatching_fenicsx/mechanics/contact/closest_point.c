/* Closest-point projection of slave points onto a chain of quadratic or smooth facets: the per-point arithmetic
   of projection.closest_points, whose docstring states the algorithm and the invariants its callers rely on.

   Facet s is the curve x_m(xi) = sum_k A_sk xi^k (projection.MasterCurve.coefficients; K = 3 quadratic, 5
   smooth).  For a point x_s the closest point solves

       f(xi) = (x_s - x_m(xi)) . x_m'(xi) = 0,        gap g = (x_s - x_m(xi)) . n      [docs/model.md §3]

   with n = sign rot90(x_m') / |x_m'|, by Newton's method on 1/2 |x_s - x_m|^2,

       xi <- xi + f / H,   H = |x_m'|^2 - (x_s - x_m) . x_m''  (Gauss-Newton, H = |x_m'|^2, where H <= 0.1 |x_m'|^2)

   bounded to the facet's search range; the iterations stop when no xi of the batch moved by 1e-14.  Beyond a
   free end the end facet continues as its tangent line and the end factor is phi = (1 - r^2)^2,
   r = overshoot / end_rounding.

   Every product and sum is rounded on its own (compiled with -ffp-contract=off) and in the order of the NumPy
   code this replaced, whose element-wise arithmetic rounds so; the facet basis's sums are fused multiply-adds,
   as NumPy's matrix product (OpenBLAS) formed them: case 1's history.csv is the NumPy code's bit for bit. */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "closest_point.h"

/* The closest points of P points (projection.ClosestPoints): seg, then the fields of closest_points' real in
   this order, P rows each. */
typedef struct {
    int64_t *seg;        /* (P,) facet */
    double *xi;          /* (P,) parameter on the facet */
    double *g;           /* (P,) gap [R_i] */
    double *n;           /* (P, 2) unit outward normal */
    double *tau;         /* (P, 2) tangent x_m' [R_i] */
    double *l2;          /* (P,) tau . tau [R_i^2] */
    double *curvature;   /* (P, 2) x_m'' [R_i] */
    double *kappa;       /* (P,) n . x_m'' [R_i] */
    double *dist;        /* (P,) distance to the facet at the selection stage [R_i] */
    double *phi;         /* (P,) end factor */
    double *dphi;        /* (P,) its first ... */
    double *d2phi;       /* (P,) ... and second derivative in xi */
    double *L;           /* (P, K) facet basis at xi */
    double *dL;          /* (P, K) its first ... */
    double *d2L;         /* (P, K) ... and second derivative in xi */
} closest_t;

#define MAX_K 5         /* points per facet */
#define MAX_COLUMNS 4   /* facets projected on at the selection: the nearest chord's, its neighbours, the held one */
#define CONVERGED 1e-14 /* a projection has converged when no xi moved by more */
#define PREFERENCE 1e-12 /* a tie at a vertex: prefer a facet that contains the projection [R_i] */

static double clip01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }

/* x_m and (unless dx is NULL) x_m', x_m'' at t of the facet curve with power coefficients A (K, 2) (Horner). */
static void polynomial(const double *A, int64_t K, double t, double *x, double *dx, double *d2x)
{
    for (int c = 0; c < 2; ++c) {
        double value = A[2 * (K - 1) + c];
        for (int64_t k = K - 2; k >= 0; --k)
            value = value * t + A[2 * k + c];
        x[c] = value;
        if (!dx)
            continue;
        double d = (double)(K - 1) * A[2 * (K - 1) + c], d2 = (double)((K - 1) * (K - 2)) * A[2 * (K - 1) + c];
        for (int64_t k = K - 2; k >= 1; --k) {
            d = d * t + (double)k * A[2 * k + c];
            if (k >= 2)
                d2 = d2 * t + (double)(k * (k - 1)) * A[2 * k + c];
        }
        dx[c] = d;
        d2x[c] = d2;
    }
}

/* Whether xi on facet s lies beyond a free end of the surface (there the facet continues as a straight line). */
static int continued(const curve_t *curve, int64_t s, double xi)
{
    return (curve->free_start && s == 0 && xi < 0.0) || (curve->free_end && s == curve->S - 1 && xi > 1.0);
}

/* x_m, x_m', x_m'' at xi; where linear, on the tangent line at the facet's nearer end (x_m'' = 0). */
static void facet_curve(const double *A, int64_t K, double xi, int linear, double *x, double *dx, double *d2x)
{
    if (!linear) {
        polynomial(A, K, xi, x, dx, d2x);
        return;
    }
    const double end = clip01(xi);
    polynomial(A, K, end, x, dx, d2x);
    for (int c = 0; c < 2; ++c) {
        x[c] = x[c] + (xi - end) * dx[c];
        d2x[c] = 0.0;
    }
}

/* The bounds of xi searched on facet s: [-inner_reach, 1 + inner_reach] on inner facets, as far as the fading
   continuation reaches beyond a free end. */
static void search_range(const curve_t *curve, const search_t *search, int64_t s, double *low, double *high)
{
    const double reach = 1.0 + (curve->end_rounding > 0.0 ? curve->end_rounding : 0.0);
    *low = curve->free_start && s == 0 ? -reach : -search->inner_reach;
    *high = curve->free_end && s == curve->S - 1 ? 1.0 + reach : 1.0 + search->inner_reach;
}

static int at_search_limit(const curve_t *curve, const search_t *search, int64_t s, double xi)
{
    double low, high;
    search_range(curve, search, s, &low, &high);
    return xi <= low || xi >= high;
}

/* Newton's method for the closest points xi (P, width) of the points (P, 2) on the facets (P, width), at most
   iterations steps: the batch stops when no xi moved by CONVERGED. */
static void project(const curve_t *curve, const search_t *search, const double *A, const double *points,
                    int64_t P, int width, const int64_t *facet, double *xi, int iterations)
{
    const int64_t K = curve->K;
    for (int it = 0; it < iterations; ++it) {
        int converged = 1;
        for (int64_t i = 0; i < P * width; ++i) {
            const double *x_s = points + 2 * (i / width);
            const int64_t s = facet[i];
            double low, high, x[2], tau[2], curv[2];
            search_range(curve, search, s, &low, &high);
            facet_curve(A + 2 * K * s, K, xi[i], continued(curve, s, xi[i]), x, tau, curv);
            const double r0 = x_s[0] - x[0], r1 = x_s[1] - x[1];
            const double l2 = tau[0] * tau[0] + tau[1] * tau[1];
            double hessian = l2 - (r0 * curv[0] + r1 * curv[1]);  /* of 1/2 |x_s - x_m(xi)|^2 */
            if (!(hessian > 0.1 * l2))  /* far from a curved facet the distance is not convex in xi */
                hessian = l2;
            double next = xi[i] + (r0 * tau[0] + r1 * tau[1]) / hessian;
            next = next < low ? low : next;
            next = next > high ? high : next;
            if (!(fabs(next - xi[i]) < CONVERGED))
                converged = 0;
            xi[i] = next;
        }
        if (converged)
            break;
    }
}

/* Parameter of the projection of x_s onto facet s's chord (its vertices' segment, unbounded). */
static double chord_xi(const double *y, int64_t K, int64_t s, const double *x_s)
{
    const double *x1 = y + 2 * K * s, *x2 = x1 + 4;
    const double t0 = x2[0] - x1[0], t1 = x2[1] - x1[1];
    return ((x_s[0] - x1[0]) * t0 + (x_s[1] - x1[1]) * t1) / (t0 * t0 + t1 * t1);
}

/* Distance from x_s to facet s's chord, less PREFERENCE where its projection lies on the chord. */
static double chord_key(const double *y, int64_t K, int64_t s, const double *x_s)
{
    const double *x1 = y + 2 * K * s, *x2 = x1 + 4;
    const double t0 = x2[0] - x1[0], t1 = x2[1] - x1[1];
    const double xi = chord_xi(y, K, s, x_s), on = clip01(xi);
    const double d0 = x_s[0] - (x1[0] + on * t0), d1 = x_s[1] - (x1[1] + on * t1);
    return sqrt(d0 * d0 + d1 * d1) - (xi >= 0.0 && xi <= 1.0 ? PREFERENCE : 0.0);
}

/* The seed points (S, seeds_count, 2) of every facet: x_m at each seed parameter (a sum of powers). */
static void seed_points(const curve_t *curve, const search_t *search, double *seeds)
{
    const int64_t K = curve->K, Q = search->seeds_count;
    for (int64_t s = 0; s < curve->S; ++s)
        for (int64_t q = 0; q < Q; ++q) {
            const double *A = curve->coefficients + 2 * K * s;
            double power = 1.0, *x = seeds + 2 * (s * Q + q);
            x[0] = x[1] = 0.0;
            for (int64_t k = 0; k < K; ++k) {
                x[0] += power * A[2 * k];
                x[1] += power * A[2 * k + 1];
                power *= search->seeds[q];
            }
        }
}

/* The parameter of the seed point of facet s closest to x_s. */
static double closest_seed(const search_t *search, const double *seeds, int64_t s, const double *x_s)
{
    const int64_t Q = search->seeds_count;
    double best = INFINITY, start = search->seeds[0];
    for (int64_t q = 0; q < Q; ++q) {
        const double *x = seeds + 2 * (s * Q + q);
        const double o0 = x_s[0] - x[0], o1 = x_s[1] - x[1], d2 = o0 * o0 + o1 * o1;
        if (q == 0 || d2 < best) {
            best = d2;
            start = search->seeds[q];
        }
    }
    return start;
}

/* The candidate facets each point projects on (the nearest chord's, its two neighbours', the held one's) and
   where their projections start: facet (P, width), column (P, width) in the window, xi (P, width). */
static void candidate_facets(int64_t P, const double *points, const curve_t *curve, const search_t *search,
                             const double *seeds, int64_t C, const int64_t *candidates, const int64_t *held,
                             int width, int64_t *facet, int64_t *column, int *is_held, double *xi)
{
    const int64_t K = curve->K;
    for (int64_t p = 0; p < P; ++p) {
        const double *x_s = points + 2 * p;
        const int64_t *window = candidates ? candidates + p * C : NULL;
        int64_t nearest = 0;
        double nearest_key = INFINITY;
        for (int64_t c = 0; c < C; ++c) {
            const double key = chord_key(curve->facets, K, window ? window[c] : c, x_s);
            if (c == 0 || key < nearest_key) {
                nearest = c;
                nearest_key = key;
            }
        }
        int64_t cols[MAX_COLUMNS] = {nearest - 1, nearest, nearest + 1, nearest};
        is_held[p] = 0;
        if (held)
            for (int64_t c = 0; c < C; ++c)
                if ((window ? window[c] : c) == held[p]) {
                    cols[3] = c;
                    is_held[p] = 1;
                    break;
                }
        for (int j = 0; j < width; ++j) {
            const int64_t col = cols[j] < 0 ? 0 : (cols[j] > C - 1 ? C - 1 : cols[j]);
            const int64_t s = window ? window[col] : col;
            const int64_t i = p * width + j;
            column[i] = col;
            facet[i] = s;
            xi[i] = search->seeds_count ? closest_seed(search, seeds, s, x_s)
                                        : clip01(chord_xi(curve->facets, K, s, x_s));
        }
    }
}

/* Each point's facet among its projected ones (out seg, xi, dist; and its column in the window): the closest
   wins (at a tie one that contains the projection), unless the hysteresis keeps the held one (last column). */
static void choose(int64_t P, const double *points, const curve_t *curve, const search_t *search,
                   const double *A, int width, const int64_t *facet, const int64_t *column, const int *is_held,
                   const double *xi, closest_t *out, int64_t *chosen_column)
{
    const int64_t K = curve->K;
    for (int64_t p = 0; p < P; ++p) {
        const double *x_s = points + 2 * p;
        double dist[MAX_COLUMNS];
        int in_range[MAX_COLUMNS], best = 0;
        double best_key = INFINITY;
        for (int j = 0; j < width; ++j) {
            const int64_t i = p * width + j;
            double x[2];
            polynomial(A + 2 * K * facet[i], K, clip01(xi[i]), x, NULL, NULL);
            const double o0 = x_s[0] - x[0], o1 = x_s[1] - x[1];
            dist[j] = sqrt(o0 * o0 + o1 * o1);
            in_range[j] = xi[i] >= 0.0 && xi[i] <= 1.0;
            const double key = dist[j] - (in_range[j] ? PREFERENCE : 0.0);
            if (j == 0 || key < best_key) {
                best = j;
                best_key = key;
            }
        }
        if (is_held[p]) {
            const int j = width - 1;
            const double xi_held = xi[p * width + j];
            const int near_vertex = xi_held >= -search->vertex_hysteresis && xi_held <= 1.0 + search->vertex_hysteresis;
            /* in the overlap of two facets' continuations (a point inside a kink) no facet contains the
               projection: keep the held one until another one does */
            int contained_elsewhere = 0;
            for (int k = 0; k < width; ++k)
                contained_elsewhere |= in_range[k] && dist[k] < dist[j];
            const int in_kink = fabs(xi_held - 0.5) <= 0.5 + search->kink_hysteresis && !contained_elsewhere
                                && !at_search_limit(curve, search, facet[p * width + j], xi_held);
            if (near_vertex || in_kink)
                best = j;
        }
        out->seg[p] = facet[p * width + best];
        chosen_column[p] = column[p * width + best];
        out->xi[p] = xi[p * width + best];
        out->dist[p] = dist[best];
    }
}

/* End factor phi(xi) and its xi-derivatives: 1 on the surface, (1 - r^2)^2 beyond a free end, r = overshoot / rho. */
static void end_factor(const curve_t *curve, const search_t *search, int64_t s, double xi, double *phi,
                       double *dphi, double *d2phi)
{
    double over = 0.0, side = 0.0;
    if (curve->free_start && s == 0 && xi < 0.0) {
        over = -xi;
        side = -1.0;
    } else if (curve->free_end && s == curve->S - 1 && xi > 1.0) {
        over = xi - 1.0;
        side = 1.0;
    }
    const double rho = curve->end_rounding;
    if (rho <= 0.0) {
        *phi = over <= search->end_tolerance ? 1.0 : 0.0;
        *dphi = *d2phi = 0.0;
        return;
    }
    const double r = over / rho, fade = 1.0 - r * r;
    const int inside = r < 1.0;
    *phi = inside ? fade * fade : 0.0;
    *dphi = inside ? -4.0 * r * fade * side / rho : 0.0;
    *d2phi = inside && over > 0.0 ? (12.0 * (r * r) - 4.0) / (rho * rho) : 0.0;
}

/* The local geometry at each point's closest point (seg, xi): gap, normal, tangent, curvature, end factor,
   facet basis. */
static void geometry(int64_t P, const double *points, const curve_t *curve, const search_t *search,
                     const double *A, closest_t *out)
{
    const int64_t K = curve->K, width = 3 * K;
    for (int64_t p = 0; p < P; ++p) {
        const int64_t s = out->seg[p];
        const double xi = out->xi[p], *x_s = points + 2 * p;
        const int linear = continued(curve, s, xi);
        double x[2], *tau = out->tau + 2 * p, *curv = out->curvature + 2 * p, *n = out->n + 2 * p;
        facet_curve(A + 2 * K * s, K, xi, linear, x, tau, curv);
        const double l2 = tau[0] * tau[0] + tau[1] * tau[1], length = sqrt(l2), sign = curve->sign[s];
        n[0] = sign * -tau[1] / length;
        n[1] = sign * tau[0] / length;
        out->l2[p] = l2;
        out->g[p] = (x_s[0] - x[0]) * n[0] + (x_s[1] - x[1]) * n[1];
        out->kappa[p] = n[0] * curv[0] + n[1] * curv[1];
        end_factor(curve, search, s, xi, out->phi + p, out->dphi + p, out->d2phi + p);
        /* the basis and its derivatives at xi, or on the tangent line at the nearer end where linear */
        const double t = linear ? clip01(xi) : xi;
        double values[3 * MAX_K], power[MAX_K];
        power[0] = 1.0;
        for (int64_t k = 1; k < K; ++k)
            power[k] = power[k - 1] * t;
        for (int64_t j = 0; j < width; ++j) {
            double sum = 0.0;
            for (int64_t k = 0; k < K; ++k)  /* fused, as a BLAS matrix product sums */
                sum = fma(power[k], curve->basis[k * width + j], sum);
            values[j] = sum;
        }
        for (int64_t j = 0; j < K; ++j) {
            out->L[p * K + j] = linear ? values[j] + (xi - t) * values[K + j] : values[j];
            out->dL[p * K + j] = values[K + j];
            out->d2L[p * K + j] = linear ? 0.0 : values[2 * K + j];
        }
    }
}

int closest_points(int64_t P, const double *points, const curve_t *curve, const search_t *search, int64_t C,
                   const int64_t *candidates, const int64_t *held, int64_t *seg, double *real, int *escaped)
{
    const int64_t K = curve->K;
    if (K < 3 || K > MAX_K)
        return -2;
    closest_t fields = {seg, real, real + P, real + 2 * P, real + 4 * P, real + 6 * P, real + 7 * P, real + 9 * P,
                        real + 10 * P, real + 11 * P, real + 12 * P, real + 13 * P, real + 14 * P,
                        real + (14 + K) * P, real + (14 + 2 * K) * P};
    closest_t *out = &fields;
    const int width = held ? 4 : 3;
    int64_t *facet = calloc((size_t)(P * width + 1), sizeof(int64_t));
    int64_t *column = calloc((size_t)(P * width + 1), sizeof(int64_t));
    double *xi = calloc((size_t)(P * width + 1), sizeof(double));
    int *is_held = calloc((size_t)(P + 1), sizeof(int));
    int64_t *chosen_column = calloc((size_t)(P + 1), sizeof(int64_t));
    double *seeds = calloc((size_t)(2 * curve->S * search->seeds_count + 1), sizeof(double));
    int status = seeds && facet && column && xi && is_held && chosen_column ? 0 : -1;
    if (status == 0) {
        const double *A = curve->coefficients;
        seed_points(curve, search, seeds);
        candidate_facets(P, points, curve, search, seeds, C, candidates, held, width, facet, column, is_held, xi);
        project(curve, search, A, points, P, width, facet, xi, search->selection_iterations);
        choose(P, points, curve, search, A, width, facet, column, is_held, xi, out, chosen_column);
        project(curve, search, A, points, P, 1, out->seg, out->xi, search->projection_iterations);
        geometry(P, points, curve, search, A, out);
        /* the closest facet may lie beyond the window: the step must be redone */
        *escaped = 0;
        for (int64_t p = 0; candidates && p < P; ++p) {
            const int64_t s = out->seg[p];
            const double x = out->xi[p];
            const int beyond = (chosen_column[p] == 0 && x < 0.0 && s > 0)
                               || (chosen_column[p] == C - 1 && x > 1.0 && s < curve->S - 1);
            if (beyond && ((out->g[p] < 0.0 && out->phi[p] > 0.0) || at_search_limit(curve, search, s, x)))
                *escaped = 1;
        }
    }
    free(facet);
    free(column);
    free(xi);
    free(is_held);
    free(chosen_column);
    free(seeds);
    return status;
}

/* Declarations of closest_point.c (cffi's cdef reads them too: plain C, no preprocessor lines). */

/* A master surface in its current configuration (projection.MasterCurve). */
typedef struct {
    int64_t S;                /* facets, ordered along the surface */
    int64_t K;                /* points per facet: 3 (quadratic), 5 (smooth) */
    const double *facets;     /* (S, K, 2) each facet's points [R_i] */
    const double *coefficients; /* (S, K, 2) each facet's curve in powers of xi: x_m = sum_k A_k xi^k [R_i] */
    const double *sign;       /* (S,) +1/-1: outward normal = sign rot90(x_m') / |x_m'| */
    const double *basis;      /* (K, 3 K) the facet basis, then its first and second derivatives, as
                                 polynomials: column j = sum_k basis[k][j] xi^k */
    int free_start, free_end; /* whether the first / last vertex is a free end */
    double end_rounding;      /* facet lengths over which a spring fades beyond a free end (0: cut there) */
} curve_t;

/* The search's settings (projection.py's constants). */
typedef struct {
    int selection_iterations;   /* Newton steps on each candidate facet, to choose one */
    int projection_iterations;  /* at most on the chosen facet, to roundoff */
    double vertex_hysteresis;   /* a held facet is kept while xi is within [-h, 1 + h] ... */
    double kink_hysteresis;     /* ... and within [-h, 1 + h] inside a kink */
    double inner_reach;         /* inner facets are searched within [-r, 1 + r] */
    double end_tolerance;       /* on xi at a free end with end_rounding = 0 */
    int64_t seeds_count;        /* 0: a facet's projection starts from its chord's (quadratic facets) */
    const double *seeds;        /* (seeds_count,) else from the closest of these parameters (smooth facets) */
} search_t;

/* The closest points of points (P, 2) [R_i] on curve among each point's candidates (P, C) facets (NULL: every
   facet, C = S); held (P,) each point's previous facet (NULL: no hysteresis).  Writes seg (P,) and real
   ((14 + 3 K) P,): the fields of closest_point.c's closest_t one after the other, each P rows; sets *escaped.
   Returns 0; -1 out of memory, -2 facets of K points not 3 to 5. */
int closest_points(int64_t P, const double *points, const curve_t *curve, const search_t *search, int64_t C,
                   const int64_t *candidates, const int64_t *held, int64_t *seg, double *real, int *escaped);

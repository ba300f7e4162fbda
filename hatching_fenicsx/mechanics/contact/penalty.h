/* Declarations of penalty.c (cffi's cdef reads them too: plain C, no preprocessor lines). */

/* The current area weights w (A,) [R_i^2] of A slave points (rows point (A,) of the slave surface's arrays) and
   their derivatives dw (A, 6) [R_i] w.r.t. the points' 6 facet dofs: scale (P,) = 2 pi x the rule's weights,
   r (A,) the points' current radius [R_i], dX (P, 2) dX/dxi at rest [R_i], basis and dbasis (P, 3) the facet's
   basis N_a and N_a' at the points, rows (P, 3) the facet nodes' rows in u (., 2), the nodes' displacements
   [R_i]. */
void slave_area(int64_t A, const int64_t *point, const double *scale, const double *r, const double *dX,
                const double *basis, const double *dbasis, const int64_t *rows, const double *u, double *w,
                double *dw);

/* The springs' data at A active points (penalty.point_terms): rows into the closest points' arrays and into the
   slave surface's. */
typedef struct {
    const int64_t *closest;     /* (A,) each point's row in the closest points' arrays below */
    const int64_t *seg;         /* (P,) master facet of each closest point */
    const double *L, *dL, *d2L; /* (P, KB) the master curve's basis at xi and its xi-derivatives */
    const double *n, *tau, *curvature;  /* (P, 2) normal, x_m' [R_i], x_m'' [R_i] */
    const double *g, *l2, *kappa;       /* (P,) gap [R_i], tau . tau [R_i^2], n . x_m'' [R_i] */
    const double *phi, *dphi, *d2phi;   /* (P,) end factor and its xi-derivatives */
    const double *B;            /* (S, KB, n) each master facet's nodes' weights in its curve: M = L B */
    const int64_t *point;       /* (A,) each point's row in the slave surface's N */
    const double *N;            /* (P_s, 3) the slave facet's basis at its points */
    const double *w;            /* (A,) area weights [R_i^2] */
    const double *dw;           /* (A, 6) their derivatives w.r.t. the slave's dofs [R_i]; NULL: reference area */
} springs_t;

/* Writes residual (A, D) [E_i^a R_i^2] and, unless NULL, jacobian (A, D, D) [E_i^a R_i], D = 6 + 2 n, of the
   springs of stiffness k = K/delta_n x w_pass [E_i^a / R_i]; coupling 0 leaves out the blocks coupling the
   slave's dofs and the master's.  Returns 0; -2 if KB or n is too large. */
int spring_terms(int64_t A, int64_t KB, int64_t n_master, const springs_t *in, double k, int coupling,
                 double *residual, double *jacobian);

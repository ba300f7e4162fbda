/* The penalty springs' residual and exact Jacobian per slave point [Eqs. 4-5]: the per-point arithmetic of
   penalty.point_terms and slave_weights, whose module docstring derives it.

   Traction on the slave T = -(K/delta_n) g n for g <= 0; per point the residual is k w G,
   G = grad(1/2 phi g^2) = phi g c + 1/2 g^2 phi' dxi, and the Jacobian

       k w [phi (c c^T + g Hess g) + g phi' (c dxi^T + dxi c^T) + 1/2 g^2 phi'' dxi dxi^T + 1/2 g^2 phi' d2xi]
       + k G (dw/dq)^T,

   with the dof vectors (slave facet's 3 nodes, then the master's n, 2 components each)
   c = (N n, -M n), a = (N tau, -M tau), b = (0, M' n), m = l^2 - g kappa, dxi = (a + g b) / m,

       Hess g = -kappa / (l^2 m) a a^T - (a b^T + b a^T) / m - g / m b b^T,

   and, beyond a free end only (phi' != 0, where the facet's continuation is straight), with the per-dof
   2-vectors D = dx_s - dx_m, T = dx_m', T2 = dx_m'':

       d2xi = (f_qq + f_qxi dxi^T + dxi f_qxi^T + f_xixi dxi dxi^T) / m,
       f_qq = D T^T + T D^T,  f_qxi = D . x_m'' - 2 T . tau + g T2 . n,  f_xixi = -3 tau . x_m''.

   The area weight: reference w = w_q 2 pi R |dX/dxi| (given), current [Eq. 4] w = w_q 2 pi r |t|,
   t = dx/dxi = sum_a N_a' x_a, dw/dx_a = w_q 2 pi (N_a |t| e_r + r N_a' t / |t|). */

#include <math.h>
#include <stdint.h>

#include "penalty.h"

#define MAX_KB 5        /* points of a master facet curve: 3 quadratic, 5 smooth */
#define MAX_NODES 10    /* the slave facet's 3 nodes and the master's n <= 7 */
#define MAX_D (2 * MAX_NODES)

void slave_area(int64_t A, const int64_t *point, const double *scale, const double *r, const double *dX,
                const double *basis, const double *dbasis, const int64_t *rows, const double *u, double *w,
                double *dw)
{
    for (int64_t p = 0; p < A; ++p) {
        const int64_t q = point[p];
        double t[2];
        for (int c = 0; c < 2; ++c) {
            double sum = 0.0;
            for (int a = 0; a < 3; ++a)
                sum += dbasis[3 * q + a] * u[2 * rows[3 * q + a] + c];
            t[c] = dX[2 * q + c] + sum;
        }
        const double speed = sqrt(t[0] * t[0] + t[1] * t[1]), ratio = r[p] / speed;
        w[p] = scale[q] * r[p] * speed;
        for (int a = 0; a < 3; ++a) {
            dw[6 * p + 2 * a] = scale[q] * (basis[3 * q + a] * speed + ratio * dbasis[3 * q + a] * t[0]);
            dw[6 * p + 2 * a + 1] = scale[q] * (ratio * dbasis[3 * q + a] * t[1]);
        }
    }
}

/* d2xi (D, D) of one point (header comment): node weights of D (N, -M), of T (0, M') and of T2 (0, M''). */
static void xi_hessian(int D, const double *wD, const double *wT, const double *wT2, const double *n,
                       const double *tau, const double *curvature, double g, double m, const double *dxi,
                       double *d2xi)
{
    double f_qxi[MAX_D];
    for (int i = 0; i < D; ++i) {
        const int node = i / 2, c = i % 2;
        f_qxi[i] = wD[node] * curvature[c] - 2.0 * wT[node] * tau[c] + g * wT2[node] * n[c];
    }
    const double f_xixi = -3.0 * (tau[0] * curvature[0] + tau[1] * curvature[1]);
    for (int i = 0; i < D; ++i)
        for (int j = 0; j < D; ++j) {
            const double f_qq = i % 2 == j % 2 ? wD[i / 2] * wT[j / 2] + wT[i / 2] * wD[j / 2] : 0.0;
            d2xi[i * D + j] = (f_qq + f_qxi[i] * dxi[j] + dxi[i] * f_qxi[j] + f_xixi * dxi[i] * dxi[j]) / m;
        }
}

int spring_terms(int64_t A, int64_t KB, int64_t n_master, const springs_t *in, double k, int coupling,
                 double *residual, double *jacobian)
{
    if (KB > MAX_KB || n_master + 3 > MAX_NODES)
        return -2;
    const int nodes = 3 + (int)n_master, D = 2 * nodes;
    for (int64_t p = 0; p < A; ++p) {
        const int64_t row = in->closest[p], s = in->seg[row];
        /* node weights: the slave's N_a, then the master's -M_b (and M_b', M_b'' for b, T and T2) */
        double slave_minus_master[MAX_NODES], master_d1[MAX_NODES] = {0}, master_d2[MAX_NODES] = {0};
        for (int a = 0; a < 3; ++a)
            slave_minus_master[a] = in->N[3 * in->point[p] + a];
        for (int64_t b = 0; b < n_master; ++b) {
            double M = 0.0, dM = 0.0, d2M = 0.0;
            for (int64_t j = 0; j < KB; ++j) {
                const double B = in->B[(s * KB + j) * n_master + b];
                M += in->L[row * KB + j] * B;
                dM += in->dL[row * KB + j] * B;
                d2M += in->d2L[row * KB + j] * B;
            }
            slave_minus_master[3 + b] = -M;
            master_d1[3 + b] = dM;
            master_d2[3 + b] = d2M;
        }
        const double *n = in->n + 2 * row, *tau = in->tau + 2 * row, *curvature = in->curvature + 2 * row;
        const double g = in->g[row], l2 = in->l2[row], kappa = in->kappa[row], kw = k * in->w[p];
        const double phi = in->phi[row], dphi = in->dphi[row], d2phi = in->d2phi[row];
        const double m = l2 - g * kappa;
        double U[4][MAX_D], grad[MAX_D];  /* the dof vectors c, a, b, dxi; G */
        for (int i = 0; i < D; ++i) {
            const int node = i / 2, c = i % 2;
            U[0][i] = slave_minus_master[node] * n[c];
            U[1][i] = slave_minus_master[node] * tau[c];
            U[2][i] = master_d1[node] * n[c];
            U[3][i] = (U[1][i] + g * U[2][i]) / m;
            grad[i] = phi * g * U[0][i] + 0.5 * g * g * dphi * U[3][i];
            residual[p * D + i] = kw * grad[i];
        }
        if (!jacobian)
            continue;
        double W[4][4] = {{0}};  /* k w Hess(1/2 phi g^2) = U W U^T, less the phi' d2xi term */
        W[0][0] = kw * phi;
        W[1][1] = -kw * phi * g * kappa / (l2 * m);
        W[1][2] = W[2][1] = -kw * phi * g / m;
        W[2][2] = -kw * phi * g * g / m;
        W[0][3] = W[3][0] = kw * g * dphi;
        W[3][3] = 0.5 * kw * g * g * d2phi;
        double UW[MAX_D][4];
        for (int i = 0; i < D; ++i)
            for (int q = 0; q < 4; ++q) {
                double sum = 0.0;
                for (int r = 0; r < 4; ++r)
                    sum += U[r][i] * W[r][q];
                UW[i][q] = sum;
            }
        double *K = jacobian + p * D * D;
        for (int i = 0; i < D; ++i)
            for (int j = 0; j < D; ++j) {
                double sum = 0.0;
                for (int q = 0; q < 4; ++q)
                    sum += UW[i][q] * U[q][j];
                K[i * D + j] = sum;
            }
        if (dphi != 0.0) {  /* beyond the rim corner phi depends on xi: add 1/2 k w g^2 phi' d2xi */
            double d2xi[MAX_D * MAX_D];
            xi_hessian(D, slave_minus_master, master_d1, master_d2, n, tau, curvature, g, m, U[3], d2xi);
            const double scale = 0.5 * kw * g * g * dphi;
            for (int i = 0; i < D * D; ++i)
                K[i] += scale * d2xi[i];
        }
        if (in->dw)  /* the current area moves with the slave's nodes */
            for (int i = 0; i < D; ++i)
                for (int j = 0; j < 6; ++j)
                    K[i * D + j] += k * grad[i] * in->dw[6 * p + j];
        if (!coupling)  /* drop the blocks that couple the two bodies */
            for (int i = 0; i < D; ++i)
                for (int j = 0; j < D; ++j)
                    if ((i < 6) != (j < 6))
                        K[i * D + j] = 0.0;
    }
    return 0;
}

/* The paper's two-link arm, M(q), C(q, q̇) q̇ and G(q), once in C (pure C), for TwoLinkModel.dynamics's
 * kernel (adbsmc_ros.core._kernels' two_link), TwoDofPlant's RK4 (sim_bridge/csrc/twolink_rk4.h) and the
 * offline closed loop (adbsmc_ros.offline._loop_kernels).
 *
 * Every term of M, C q̇, G is a constant of the arm times cos q2, sin q2, cos q1 or cos(q1 + q2) (or a
 * constant): the constants are packed by the Python side (TwoLinkModel.kernel_terms, models.py, from its
 * TWO_LINK_CONSTANTS table), each computed as its Python twin computes it — TwoLinkModel.dynamics with
 * l², TwoLinkModel.fd2 with l·l — so that each kernel is its own reference's operations, bit for bit. */
#ifndef ADBSMC_TWOLINK_H
#define ADBSMC_TWOLINK_H

#include <math.h>
#include "kconsts.h"

/* the arm's constants (models.py's TWO_LINK_CONSTANTS) */
#define TWOLINK_CONSTS(V, S)                                                                                       \
    S(m11_0)  /* (m1 + m2) l1² + m2 l2² */                                                                         \
    S(m11_c2) /* 2 l1 l2 m2: M11's cos q2 term */                                                                  \
    S(m12_0)  /* m2 l2² */                                                                                         \
    S(m12_c2) /* m2 l1 l2 */                                                                                       \
    S(m22)    /* m2 l2² + J2 */                                                                                    \
    S(h_s2)   /* m2 l1 l2: h = h_s2 sin q2 */                                                                      \
    S(g1_c1)  /* (m1 l2 + m2 l1) g */                                                                              \
    S(g2_c12) /* m2 l2 g */
KC_DECLARE(twolink, TWOLINK_CONSTS)

/* M = [[m11, m12], [m12, m22]], C q̇ = [cor1, cor2], G = [g1, g2], and cos q1, cos(q1 + q2) */
typedef struct {
    double m11, m12, m22, cor1, cor2, g1, g2, c1, c12;
} twolink_terms;

static inline void twolink_eval(const twolink_consts *k, double q1, double q2, double v1, double v2, twolink_terms *t)
{
    const double c2 = cos(q2), s2 = sin(q2), c1 = cos(q1), c12 = cos(q1 + q2);
    const double h = k->h_s2 * s2;
    t->m11 = k->m11_0 + k->m11_c2 * c2;
    t->m12 = k->m12_0 + k->m12_c2 * c2;
    t->m22 = k->m22;
    t->cor1 = -h * v2 * v1 - h * (v1 + v2) * v2;
    t->cor2 = h * v1 * v1;
    t->g2 = k->g2_c12 * c12;
    t->g1 = k->g1_c1 * c1 + t->g2;
    t->c1 = c1, t->c12 = c12;
}

/* TwoLinkModel.dynamics: M (2x2, row-major), nle = C q̇ + G, G */
static inline void twolink_dynamics(const twolink_consts *k, const double *q, const double *dq, double *M, double *nle,
                                    double *G)
{
    twolink_terms t;
    twolink_eval(k, q[0], q[1], dq[0], dq[1], &t);
    M[0] = t.m11, M[1] = t.m12, M[2] = t.m12, M[3] = t.m22;
    nle[0] = t.cor1 + t.g1;
    nle[1] = t.cor2 + t.g2;
    G[0] = t.g1, G[1] = t.g2;
}

#endif

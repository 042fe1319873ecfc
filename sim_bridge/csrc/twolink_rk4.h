/* TwoDofPlant's compiled RK4 period (pure C): sim_bridge._plant_kernels' rk4 and the offline 2-DOF closed
 * loop of adbsmc_ros.offline._loop_kernels run this one copy, TwoDofPlant._rk4_fast's operations in its
 * order (docs/speed.md, "The compiled path"); the arm's M, C q̇, G from twolink.h (adbsmc_ros/core/csrc). */
#ifndef ADBSMC_TWOLINK_RK4_H
#define ADBSMC_TWOLINK_RK4_H

#include <math.h>
#include "kconsts.h"
#include "twolink.h"

/* the plant's arm: TwoLinkModel.fd2's constants (the l·l form) and the plant's scale × the model
 * (two_link_plant.py's PLANT_CONSTANTS) */
#define TWOLINK_PLANT_CONSTS(V, S)                                                                                 \
    V(arm, 0, 8) /* twolink.h's TWOLINK_CONSTS, in its order */                                                    \
    S(scale)
KC_DECLARE(twolink_plant, TWOLINK_PLANT_CONSTS)

/* the state disturbance w(q, q̇) = [k cos q1 + k cos(q1+q2), k cos(q1+q2)] − b q̇ − fc tanh(q̇/v0)
 * (PaperStateDisturbance.kernel_terms, two_link_plant.py's PAPER_W_CONSTANTS) */
#define PAPER_W_CONSTS(V, S)                                                                                       \
    S(has_w)    /* 1: w acts, 0: none */                                                                           \
    S(friction) /* 1: with the friction terms */                                                                   \
    S(k)                                                                                                           \
    S(b)                                                                                                           \
    S(fc)                                                                                                          \
    S(v0)
KC_DECLARE(paper_w, PAPER_W_CONSTS)

typedef struct {
    twolink_consts arm;
    double scale;
    int has_w, friction;
    double kw, b, fc, v0;
} twolink_plant;

/* the plant from its two packed constants vectors (aligned) */
static inline twolink_plant twolink_plant_of(const double *plant, const double *w)
{
    twolink_plant_consts pc;
    paper_w_consts wc;
    twolink_plant_consts_bind(&pc, plant, 0);
    paper_w_consts_bind(&wc, w, 0);
    twolink_plant P;
    twolink_consts_bind(&P.arm, pc.arm, 0);
    P.scale = pc.scale;
    P.has_w = wc.has_w != 0.0, P.friction = wc.friction != 0.0;
    P.kw = wc.k, P.b = wc.b, P.fc = wc.fc, P.v0 = wc.v0;
    return P;
}

/* TwoLinkModel.fd2 with the torque plus w(q, q̇), operation for operation */
static inline void fd2(const twolink_plant *P, double q1, double q2, double v1, double v2, double t1, double t2,
                       double *a1, double *a2)
{
    twolink_terms T;
    twolink_eval(&P->arm, q1, q2, v1, v2, &T);
    if (P->has_w) { /* cos q1, cos(q1 + q2): the model's (libm's cos is a pure function) */
        double k = P->kw;
        double x1 = k * T.c1 + k * T.c12, x2 = k * T.c12;
        if (P->friction) {
            x1 = (x1 - P->b * v1) - P->fc * tanh(v1 / P->v0);
            x2 = (x2 - P->b * v2) - P->fc * tanh(v2 / P->v0);
        }
        t1 = t1 + x1;
        t2 = t2 + x2;
    }
    const double scale = P->scale;
    double r1 = t1 / scale - T.cor1 - T.g1;
    double r2 = t2 / scale - T.cor2 - T.g2;
    double det = T.m11 * T.m22 - T.m12 * T.m12;
    *a1 = (T.m22 * r1 - T.m12 * r2) / det;
    *a2 = (T.m11 * r2 - T.m12 * r1) / det;
}

/* the state of an RK4 period: (q, q̇) in, (q_out, q̇_out) out (2 each) */
typedef struct {
    const double *q, *dq;
    double *q_out, *dq_out;
} twolink_rk4_io;

/* the period's integration: n_substeps RK4 steps of h; |q̇| must stay within vmax */
typedef struct {
    double h;
    long n_substeps;
    double vmax;
} twolink_rk4_steps;

/* n_substeps RK4 steps of h with the torque (t1, t2) held: 1, or 0 when |q̇| left vmax (or became NaN) in a
 * sub-step (q_out, dq_out not written); t1, t2 finite (the caller checks) */
static inline int twolink_rk4(const twolink_plant *P_, const twolink_rk4_io *io, const twolink_rk4_steps *st, double t1,
                              double t2)
{
    const twolink_plant P = *P_;
    const double h = st->h, vmax = st->vmax;
    const long nsub = st->n_substeps;
    double q1 = io->q[0], q2 = io->q[1], v1 = io->dq[0], v2 = io->dq[1];
    for (long s = 0; s < nsub; s++) {
        double a1, a2, b1, b2, c1, c2, d1, d2;
        fd2(&P, q1, q2, v1, v2, t1, t2, &a1, &a2);
        fd2(&P, q1 + h / 2 * v1, q2 + h / 2 * v2, v1 + h / 2 * a1, v2 + h / 2 * a2, t1, t2, &b1, &b2);
        double vb1 = v1 + h / 2 * a1, vb2 = v2 + h / 2 * a2;
        fd2(&P, q1 + h / 2 * vb1, q2 + h / 2 * vb2, v1 + h / 2 * b1, v2 + h / 2 * b2, t1, t2, &c1, &c2);
        double vc1 = v1 + h / 2 * b1, vc2 = v2 + h / 2 * b2;
        double vd1 = v1 + h * c1, vd2 = v2 + h * c2;
        fd2(&P, q1 + h * vc1, q2 + h * vc2, vd1, vd2, t1, t2, &d1, &d2);
        q1 += h / 6 * (v1 + 2 * vb1 + 2 * vc1 + vd1);
        q2 += h / 6 * (v2 + 2 * vb2 + 2 * vc2 + vd2);
        v1 += h / 6 * (a1 + 2 * b1 + 2 * c1 + d1);
        v2 += h / 6 * (a2 + 2 * b2 + 2 * c2 + d2);
        if (!(fabs(v1) <= vmax && fabs(v2) <= vmax))
            return 0;
    }
    io->q_out[0] = q1, io->q_out[1] = q2, io->dq_out[0] = v1, io->dq_out[1] = v2;
    return 1;
}

#endif

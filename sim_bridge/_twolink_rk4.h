/* TwoDofPlant's compiled RK4 period (sim_bridge._plant_kernels' rk4, and the offline 2-DOF closed loop of
 * adbsmc_ros.experiments._loop_kernels): one copy of the arithmetic, TwoDofPlant._rk4_fast's operations in
 * its order (docs/speed.md, "The compiled path"). */
#ifndef ADBSMC_TWOLINK_RK4_H
#define ADBSMC_TWOLINK_RK4_H

#include <math.h>

typedef struct {
    double m1, m2, l1, l2, J2, g, scale; /* TwoLinkModel.fd2 of a plant scale × the model */
    int has_w, friction;
    double kw, b, fc, v0; /* w(q) = [k cos q1 + k cos(q1+q2), k cos(q1+q2)] − b q̇ − fc tanh(q̇/v0) */
} twolink;

/* TwoLinkModel.fd2 with the torque plus w(q, q̇), operation for operation */
static inline void fd2(const twolink *P, double q1, double q2, double v1, double v2, double t1, double t2, double *a1,
                       double *a2)
{
    /* cos q1, cos(q1 + q2): once for w and the model (the same values; libm's cos is a pure function) */
    const double c1 = cos(q1), c12 = cos(q1 + q2);
    if (P->has_w) {
        double k = P->kw;
        double x1 = k * c1 + k * c12, x2 = k * c12;
        if (P->friction) {
            x1 = (x1 - P->b * v1) - P->fc * tanh(v1 / P->v0);
            x2 = (x2 - P->b * v2) - P->fc * tanh(v2 / P->v0);
        }
        t1 = t1 + x1;
        t2 = t2 + x2;
    }
    const double m1 = P->m1, m2 = P->m2, l1 = P->l1, l2 = P->l2, g = P->g, scale = P->scale;
    double c2 = cos(q2), s2 = sin(q2);
    double m11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * l1 * l2 * m2 * c2;
    double m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2;
    double m22 = m2 * l2 * l2 + P->J2;
    double h = m2 * l1 * l2 * s2;
    double g2 = m2 * l2 * g * c12;
    double g1 = (m1 * l2 + m2 * l1) * g * c1 + g2;
    double r1 = t1 / scale - (-h * v2 * v1 - h * (v1 + v2) * v2) - g1;
    double r2 = t2 / scale - (h * v1 * v1) - g2;
    double det = m11 * m22 - m12 * m12;
    *a1 = (m22 * r1 - m12 * r2) / det;
    *a2 = (m11 * r2 - m12 * r1) / det;
}

/* n_substeps RK4 steps of h with the torque (t1, t2) held, from (q, dq) into (qo, dqo): 1, or 0 when |q̇|
 * left vmax (or became NaN) in a sub-step (qo, dqo not written); t1, t2 finite (the caller checks) */
static inline int twolink_rk4(const twolink *P_, const double *q, const double *dq, double t1, double t2, double h,
                              long nsub, double vmax, double *qo, double *dqo)
{
    const twolink P = *P_;
    double q1 = q[0], q2 = q[1], v1 = dq[0], v2 = dq[1];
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
    qo[0] = q1, qo[1] = q2, dqo[0] = v1, dqo[1] = v2;
    return 1;
}

#endif

/* The references, the smooth start and the disturbances in pure C (the references: JointSinusoid.__call__,
 * SmoothStart.filter's running cycle, RandomTorque._extend, PaperW.__call__; the same operations in their
 * order). */
#ifndef ADBSMC_SIGNALS_H
#define ADBSMC_SIGNALS_H

#include "kconsts.h"
#include "kmem.h"

/* JointSinusoid's constants (references.py's SINUSOID_CONSTANTS) */
#define SINUSOID_CONSTS(V, S)                                                                                      \
    S(omega)                                                                                                       \
    V(q0, 1, 0)                                                                                                    \
    V(A, 1, 0)                                                                                                     \
    V(phi, 1, 0)                                                                                                   \
    V(sin_phi, 1, 0)                                                                                               \
    V(Aw, 1, 0)     /* A ω */                                                                                      \
    V(neg_Aw2, 1, 0) /* −A ω² */
KC_DECLARE(sinusoid, SINUSOID_CONSTS)

/* the start ramp's factors r, ṙ, r̈ (computed by the caller) while it runs */
typedef struct {
    int ramping;
    double r, dr, ddr;
} sinusoid_ramp;

/* q_d, q̇_d, q̈_d (n each) at t */
static inline void sinusoid_core(const sinusoid_consts *c, ptrdiff_t n, double t, const sinusoid_ramp *rp, double *q,
                                 double *dq, double *ddq)
{
    const double wt = c->omega * t, r = rp->r, dr = rp->dr, ddr = rp->ddr;
    for (ptrdiff_t i = 0; i < n; i++) {
        double arg = wt + c->phi[i], sa = sin(arg);
        double y = c->A[i] * (sa - c->sin_phi[i]), dy = c->Aw[i] * cos(arg), ddy = c->neg_Aw2[i] * sa;
        if (rp->ramping) {
            q[i] = c->q0[i] + r * y;
            dq[i] = dr * y + r * dy;
            ddq[i] = (ddr * y + (2.0 * dr) * dy) + r * ddy;
        } else {
            q[i] = c->q0[i] + y;
            dq[i] = dy;
            ddq[i] = ddy;
        }
    }
}

/* SmoothStart.filter's running cycle on n values: cmd (finite) into the work buffer x, the τ_max clip
 * (tau_max.p NULL: none), then the rate clip to max_step, tau (the last output) updated; returns
 * limited | clipped << 1 */
static inline long smooth_filter_core(ptrdiff_t n, kin cmd, kin tau_max, double max_step, double *x, double *tau)
{
    for (ptrdiff_t i = 0; i < n; i++)
        x[i] = KI(cmd, i);
    int limited = 0, clipped = 0;
    if (tau_max.p) {
        for (ptrdiff_t i = 0; i < n; i++)
            if (fabs(x[i]) > KI(tau_max, i))
                limited = 1;
        if (limited)
            for (ptrdiff_t i = 0; i < n; i++)
                x[i] = k_clip(x[i], -KI(tau_max, i), KI(tau_max, i));
    }
    for (ptrdiff_t i = 0; i < n; i++) {
        x[i] = x[i] - tau[i];
        if (fabs(x[i]) > max_step)
            clipped = 1;
    }
    for (ptrdiff_t i = 0; i < n; i++)
        tau[i] = tau[i] + (clipped ? k_clip(x[i], -max_step, max_step) : x[i]);
    return limited | (clipped << 1);
}

/* RandomTorque's recursion over m rows of n: out[i] = x, then x = a x + b w[i] (x updated) */
static inline void ar1_core(ptrdiff_t m, ptrdiff_t n, double a, double b, kin w, double *x, double *out)
{
    for (ptrdiff_t i = 0; i < m; i++)
        for (ptrdiff_t j = 0; j < n; j++) {
            out[i * n + j] = x[j];
            x[j] = a * x[j] + b * KI(w, i * n + j);
        }
}

/* PaperW at each of the m/2 rows of q (N, 2): out = [k cos q1 + k cos(q1 + q2), k cos(q1 + q2)] */
static inline void paper_w_core(ptrdiff_t m, double k, kin q, double *out)
{
    for (ptrdiff_t i = 0; i < m; i += 2) {
        double c1 = cos(KI(q, i)), c12 = cos(KI(q, i) + KI(q, i + 1));
        out[i] = k * c1 + k * c12;
        out[i + 1] = k * c12;
    }
}

#endif

/* AISMC._law in pure C (the reference: adbsmc_ros/core/controllers/aismc.py, the same operations in its
 * order): an integral sliding surface with an adaptive switching gain (leakage σ, dead zone, K_max). */
#ifndef ADBSMC_LAW_AISMC_H
#define ADBSMC_LAW_AISMC_H

#include "law_common.h"

/* AISMC's constants (aismc.py's AISMC_CONSTANTS) */
#define AISMC_CONSTS(V, S)                                                                                         \
    V(K_D, 1, 0)                                                                                                   \
    V(K_P, 1, 0)                                                                                                   \
    V(c, 1, 0)                                                                                                     \
    V(gamma, 1, 0) /* adaptation rate */                                                                           \
    S(phi)         /* boundary layer */                                                                            \
    S(sigma)       /* leakage */                                                                                   \
    S(dead_zone)                                                                                                   \
    S(K_max)
KC_DECLARE(aismc, AISMC_CONSTS)

/* the law's state (n each, updated) and its diagnostics (written) */
typedef struct {
    double *integral; /* ∫ e dt */
    double *s0;       /* the surface's value at the first step */
    double *K_hat;    /* the adaptive gain */
    double *s_out, *K_out;
} aismc_state;

/* dt: the step's period (0 at the first step); first: this is the first step */
static inline int aismc_core(const aismc_consts *c, const law_io *io, const aismc_state *st, double dt, int first)
{
    const ptrdiff_t n = io->n;
    double *Ig = st->integral, *s0 = st->s0, *Kh = st->K_hat;
    double v[KMAXN];
    for (ptrdiff_t i = 0; i < n; i++) {
        double e = KI(io->E, i), de = KI(io->E, n + i), KD = c->K_D[i], KP = c->K_P[i];
        if (first)
            s0[i] = de + KD * e;
        Ig[i] = Ig[i] + e * dt; /* right rectangle rule */
        double si = ((de + KD * e) + KP * Ig[i]) - s0[i];
        if (dt > 0.0) {
            double as = fabs(si);
            double rate = (as <= c->dead_zone) ? 0.0 : c->gamma[i] * as;
            rate = rate - c->sigma * Kh[i];
            Kh[i] = k_clip(Kh[i] + dt * rate, 0.0, c->K_max);
        }
        st->s_out[i] = si;
        st->K_out[i] = Kh[i];
        v[i] = (((KI(io->X, 4 * n + i) - KD * de) - KP * e) - c->c[i] * si) - Kh[i] * law_sat(si / c->phi);
    }
    law_mv_nle(io, v);
    return law_finish(io);
}

#endif

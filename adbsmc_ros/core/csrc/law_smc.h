/* SMC._law in pure C (the reference: adbsmc_ros/core/controllers/smc.py, the same operations in its order):
 * s = Λ e + ė, τ = M (q̈_d − Λ ė − c s − K sat(s/φ)) + nle. */
#ifndef ADBSMC_LAW_SMC_H
#define ADBSMC_LAW_SMC_H

#include "law_common.h"

/* SMC's constants (smc.py's SMC_CONSTANTS packs them in this order) */
#define SMC_CONSTS(V, S)                                                                                           \
    V(lam, 1, 0) /* Λ */                                                                                         \
    V(c, 1, 0)   /* linear reaching gain */                                                                        \
    V(K, 1, 0)   /* switching gain */                                                                              \
    S(phi)       /* boundary layer */
KC_DECLARE(smc, SMC_CONSTS)

/* s (n) written; returns whether the command is finite */
static inline int smc_core(const smc_consts *c, const law_io *io, double *s)
{
    const ptrdiff_t n = io->n;
    double v[KMAXN];
    for (ptrdiff_t i = 0; i < n; i++) {
        double e = KI(io->E, i), de = KI(io->E, n + i);
        double si = c->lam[i] * e + de;
        s[i] = si;
        v[i] = ((KI(io->X, 4 * n + i) - c->lam[i] * de) - c->c[i] * si) - c->K[i] * law_sat(si / c->phi);
    }
    law_mv_nle(io, v);
    return law_finish(io);
}

#endif

/* CTPD._law in pure C (the reference: adbsmc_ros/core/controllers/ctpd.py): computed-torque PD,
 * τ = M (q̈_d − K_d ė − K_p e) + nle. */
#ifndef ADBSMC_LAW_CTPD_H
#define ADBSMC_LAW_CTPD_H

#include "law_common.h"

/* CTPD's constants (ctpd.py's CTPD_CONSTANTS) */
#define CTPD_CONSTS(V, S)                                                                                          \
    V(Kp, 1, 0)                                                                                                    \
    V(Kd, 1, 0)
KC_DECLARE(ctpd, CTPD_CONSTS)

static inline int ctpd_core(const ctpd_consts *c, const law_io *io)
{
    const ptrdiff_t n = io->n;
    double v[KMAXN];
    for (ptrdiff_t i = 0; i < n; i++)
        v[i] = (KI(io->X, 4 * n + i) - c->Kd[i] * KI(io->E, n + i)) - c->Kp[i] * KI(io->E, i);
    law_mv_nle(io, v);
    return law_finish(io);
}

#endif

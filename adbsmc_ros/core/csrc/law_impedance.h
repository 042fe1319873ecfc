/* JointImpedance._law in pure C (the reference: adbsmc_ros/core/controllers/impedance.py):
 * τ = −K e − D v + nle with v = q̇ or ė (no M). */
#ifndef ADBSMC_LAW_IMPEDANCE_H
#define ADBSMC_LAW_IMPEDANCE_H

#include "law_common.h"

/* the impedance's constants (impedance.py's IMPEDANCE_CONSTANTS) */
#define IMPEDANCE_CONSTS(V, S)                                                                                     \
    V(K, 1, 0) /* stiffness */                                                                                     \
    V(D, 1, 0) /* damping */
KC_DECLARE(impedance, IMPEDANCE_CONSTS)

/* dv: the damped velocity (n, any alignment: q̇ = X's row 1 or ė = E's row 1) */
static inline int impedance_core(const impedance_consts *c, const law_io *io, kin dv)
{
    const ptrdiff_t n = io->n;
    for (ptrdiff_t i = 0; i < n; i++)
        io->tau[i] = (-(c->K[i] * KI(io->E, i)) - c->D[i] * KI(dv, i)) + KI(io->nle, i);
    return law_finish(io);
}

#endif

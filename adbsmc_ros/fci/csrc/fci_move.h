/* FciRules.cycle's running cycle in pure C (the reference: adbsmc_ros/fci/rules.py, the same checks and
 * operations in its order): one cycle of a running loop (mode Move, no error, not the first command) with
 * a valid command — contact flags, the state checks (limits, speeds, reflexes), the rate rule and the
 * τ_max clamp. */
#ifndef ADBSMC_FCI_MOVE_H
#define ADBSMC_FCI_MOVE_H

#include "kconsts.h"
#include "kmem.h"

#define FCI_NJ 7

/* the rules' constants (rules.py's FCI_CONSTANTS) */
#define FCI_CONSTS(V, S)                                                                                           \
    V(tau_max, 0, 7)                                                                                               \
    V(q_min, 0, 7)                                                                                                 \
    V(q_max, 0, 7)                                                                                                 \
    V(dq_max, 0, 7)                                                                                                \
    V(reflex_lower, 0, 7)                                                                                          \
    V(reflex_upper, 0, 7)                                                                                          \
    V(cartesian_lower, 0, 6)                                                                                       \
    V(cartesian_upper, 0, 6)                                                                                       \
    S(dtau_max)   /* τ̇_max · dt */                                                                                 \
    S(dtau_limit) /* its tolerance-widened limit (_apply_command's) */
KC_DECLARE(fci, FCI_CONSTS)

/* one cycle's inputs (any alignment; tau_ext_hat, wrench_ext_hat p NULL: none) and outputs */
typedef struct {
    kin command, q, dq, tau_ext_hat, wrench_ext_hat; /* 7, 7, 7, 7, 6; the command finite */
    double *tau_sent, *tau_d;                        /* 7 each: the command as sent (in-out), as applied */
    unsigned char *contact, *c_contact;              /* 7, 6 */
    int reflex, rate_limiter;
} fci_move_io;

/* a bit set: 1 joint_position_limits_violation, 2 joint_velocity_violation, 4 joint_reflex, 8 cartesian_reflex
 * (then nothing else is written), 16 controller_torque_discontinuity (rate rule without the limiter; nothing
 * written), 32 rate-limited, 64 clamped (tau_sent, tau_d written) */
static inline long fci_move_core(const fci_consts *c, const fci_move_io *io)
{
    const kin cmd = io->command, q = io->q, dq = io->dq, th = io->tau_ext_hat, wh = io->wrench_ext_hat;
    double *sent = io->tau_sent, *taud = io->tau_d;
    /* contact flags: above the lower thresholds; non-finite counts as contact */
    for (int i = 0; i < FCI_NJ; i++)
        io->contact[i] = th.p ? !(fabs(KI(th, i)) <= c->reflex_lower[i]) : 0;
    for (int i = 0; i < 6; i++)
        io->c_contact[i] = wh.p ? !(fabs(KI(wh, i)) <= c->cartesian_lower[i]) : 0;
    /* state checks on the measured state (non-finite values are violations) */
    long code = 0;
    for (int i = 0; i < FCI_NJ; i++) {
        if (!(KI(q, i) >= c->q_min[i] && KI(q, i) <= c->q_max[i]))
            code |= 1;
        if (!(fabs(KI(dq, i)) <= c->dq_max[i]))
            code |= 2;
        if (io->reflex && th.p && !(fabs(KI(th, i)) <= c->reflex_upper[i]))
            code |= 4;
    }
    if (io->reflex && wh.p)
        for (int i = 0; i < 6; i++)
            if (!(fabs(KI(wh, i)) <= c->cartesian_upper[i]))
                code |= 8;
    if (code)
        return code;
    /* the rate rule on the command as sent, then the τ_max clamp */
    const double dtau = c->dtau_max, limit = c->dtau_limit;
    double s[FCI_NJ];
    int over = 0;
    for (int i = 0; i < FCI_NJ; i++)
        if (fabs(KI(cmd, i) - sent[i]) > limit)
            over = 1;
    if (over && !io->rate_limiter)
        return 16;
    for (int i = 0; i < FCI_NJ; i++)
        s[i] = over ? sent[i] + k_clip(KI(cmd, i) - sent[i], -dtau, dtau) : KI(cmd, i);
    if (over)
        code |= 32;
    for (int i = 0; i < FCI_NJ; i++) {
        double t = k_clip(s[i], -c->tau_max[i], c->tau_max[i]);
        if (t != s[i])
            code |= 64;
        sent[i] = s[i];
        taud[i] = t;
    }
    return code;
}

#endif

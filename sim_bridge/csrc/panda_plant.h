/* PandaPlant's per-period arithmetic around MuJoCo's mj_step1 / mj_step2 in pure C (the reference:
 * sim_bridge/panda_plant.py's numpy code, the same operations in its order): the torque sums of a period,
 * Gaz friction per physics step, divergence, q̈, τ_J, the truth's mean, the nominal model's state, the
 * τ̂_ext filter, the wrench solve, the input checks' max |τ|. */
#ifndef ADBSMC_PANDA_PLANT_H
#define ADBSMC_PANDA_PLANT_H

#include "kconsts.h"
#include "kmem.h"

#define PANDA_NJ 7

/* Gaz friction τ_f = φ1/2 tanh(φ2/2 (q̇ + φ3)) − offset (panda_plant.py's FRICTION_CONSTANTS) */
#define GAZ_CONSTS(V, S)                                                                                           \
    V(phi2_half, 0, 7)                                                                                             \
    V(phi3, 0, 7)                                                                                                  \
    V(phi1_half, 0, 7)                                                                                             \
    V(offset, 0, 7) /* φ1/2 tanh(φ2/2 φ3): τ_f(0) = 0 */
KC_DECLARE(gaz, GAZ_CONSTS)

/* a period's running sums (7 each, aligned) */
typedef struct {
    double *base;      /* τ (+ τ_ext): what every physics step applies before friction */
    double *truth_sum; /* Σ of the external torque over the period's physics steps */
    double *dq_start;  /* q̇ at the period's start */
    double *fric_sum;  /* Σ τ_f */
} panda_sums;

/* begin: 1 (base = τ (+ τ_ext), truth_sum = τ_ext · n or 0, dq_start = q̇, fric_sum = 0), 0 when τ or
 * τ_ext (te.p NULL: none) is not all finite (nothing written) */
static inline int panda_begin(kin tau, kin te, long nsub, kin qvel, const panda_sums *s)
{
    for (int i = 0; i < PANDA_NJ; i++)
        if (!isfinite(KI(tau, i)) || (te.p && !isfinite(KI(te, i))))
            return 0;
    for (int i = 0; i < PANDA_NJ; i++) {
        s->base[i] = te.p ? KI(tau, i) + KI(te, i) : KI(tau, i);
        s->truth_sum[i] = te.p ? KI(te, i) * (double)nsub : 0.0;
        s->dq_start[i] = KI(qvel, i);
        s->fric_sum[i] = 0.0;
    }
    return 1;
}

/* substep: truth_sum += qfrc_constraint (the previous physics step's; qc.p NULL: none), then qfrc_applied =
 * base − τ_f(q̇) (friction) or base, fric_sum += τ_f, tau_f = τ_f */
static inline void panda_substep(const gaz_consts *F, int friction, kin qvel, kin base, kin qc, double *qfrc_applied,
                                 double *tau_f, const panda_sums *s)
{
    if (qc.p)
        for (int i = 0; i < PANDA_NJ; i++)
            s->truth_sum[i] = s->truth_sum[i] + KI(qc, i);
    for (int i = 0; i < PANDA_NJ; i++) {
        if (friction) {
            double t = tanh(F->phi2_half[i] * (KI(qvel, i) + F->phi3[i]));
            t = t * F->phi1_half[i];
            t = t - F->offset[i];
            tau_f[i] = t;
            qfrc_applied[i] = KI(base, i) - t;
            s->fric_sum[i] = s->fric_sum[i] + t;
        } else {
            qfrc_applied[i] = KI(base, i);
        }
    }
}

/* the end of a period: its readings (any alignment) and what it writes (aligned) */
typedef struct {
    kin qpos, qvel, dq_start, tau, fric_sum, armature, qfrc_constraint; /* 7 each */
    double inv_n, control_dt, max_speed;
    double *ddq, *tau_J, *truth_sum, *truth, *nqpos, *nqvel, *nqacc; /* 7 each */
} panda_after_io;

/* after: 0 when q or q̇ is not finite or |q̇| > max_speed (nothing written), else 1 with truth_sum +=
 * qfrc_constraint, q̈ = (q̇ − q̇_start)/dt, τ_J = τ − fric_sum/n − B q̈, truth = truth_sum / n, and the nominal
 * model's state set for its gravity: nqpos = q, nqvel = 0, nqacc = q̈ */
static inline int panda_after(const panda_after_io *io)
{
    for (int i = 0; i < PANDA_NJ; i++)
        if (!isfinite(KI(io->qpos, i)) || !isfinite(KI(io->qvel, i)) || fabs(KI(io->qvel, i)) > io->max_speed)
            return 0;
    for (int i = 0; i < PANDA_NJ; i++) {
        double d = (KI(io->qvel, i) - KI(io->dq_start, i)) / io->control_dt;
        io->ddq[i] = d;
        io->tau_J[i] = (KI(io->tau, i) - KI(io->fric_sum, i) * io->inv_n) - KI(io->armature, i) * d;
        io->truth_sum[i] = io->truth_sum[i] + KI(io->qfrc_constraint, i);
        io->truth[i] = io->truth_sum[i] * io->inv_n;
        io->nqpos[i] = KI(io->qpos, i);
        io->nqvel[i] = 0.0;
        io->nqacc[i] = d;
    }
    return 1;
}

/* estimate: raw = model_torque − τ_J, hat += α (raw − hat) */
static inline void panda_estimate(kin model_torque, kin tau_J, double alpha, double *raw, double *hat)
{
    for (int i = 0; i < PANDA_NJ; i++) {
        raw[i] = KI(model_torque, i) - KI(tau_J, i);
        hat[i] = hat[i] + alpha * (raw[i] - hat[i]);
    }
}

/* wrench: 0 if J Jᵀ + εI is not positive definite, else 1 with out = F̂ = (J Jᵀ + εI)⁻¹ J τ,
 * ε = 1e-12 trace(J Jᵀ)/6, by Cholesky (J (6, 7) row-major) */
static inline int panda_wrench(kin J, kin tau, double *out)
{
    double A[36], b[6], L[36];
    double tr = 0.0;
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 6; j++) {
            double acc = 0.0;
            for (int k = 0; k < PANDA_NJ; k++)
                acc += KI(J, i * PANDA_NJ + k) * KI(J, j * PANDA_NJ + k);
            A[i * 6 + j] = acc;
        }
        tr += A[i * 6 + i];
        double acc = 0.0;
        for (int k = 0; k < PANDA_NJ; k++)
            acc += KI(J, i * PANDA_NJ + k) * KI(tau, k);
        b[i] = acc;
    }
    const double eps = 1e-12 * tr / 6.0;
    for (int i = 0; i < 6; i++)
        A[i * 6 + i] += eps;
    for (int j = 0; j < 6; j++) {
        double d = A[j * 6 + j];
        for (int k = 0; k < j; k++)
            d -= L[j * 6 + k] * L[j * 6 + k];
        if (!(d > 0.0))
            return 0;
        d = sqrt(d);
        L[j * 6 + j] = d;
        for (int i = j + 1; i < 6; i++) {
            double v = A[i * 6 + j];
            for (int k = 0; k < j; k++)
                v -= L[i * 6 + k] * L[j * 6 + k];
            L[i * 6 + j] = v / d;
        }
    }
    for (int i = 0; i < 6; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++)
            v -= L[i * 6 + k] * b[k];
        b[i] = v / L[i * 6 + i];
    }
    for (int i = 5; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < 6; k++)
            v -= L[k * 6 + i] * b[k];
        b[i] = v / L[i * 6 + i];
    }
    for (int i = 0; i < 6; i++)
        out[i] = b[i];
    return 1;
}

/* max |x_i| as np.abs(x).max() (NaN when a value is NaN; 0.0 when empty) */
static inline double panda_absmax(kin x, ptrdiff_t n)
{
    double m = 0.0;
    for (ptrdiff_t i = 0; i < n; i++) {
        double v = fabs(KI(x, i));
        if (isnan(v))
            return v;
        if (v > m)
            m = v;
    }
    return m;
}

#endif

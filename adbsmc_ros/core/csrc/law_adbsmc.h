/* ADBSMC._law with its observer in pure C (the reference: adbsmc_ros/core/controllers/adbsmc.py and
 * observer.py, the same operations in their order; the observer's (M + dt X⁻¹)⁻¹ (z − r) a Cholesky solve
 * instead of the model's inverse). Two extensions run it: adbsmc_ros.core._kernels (the per-call kernel)
 * and adbsmc_ros.offline._loop_kernels (the offline 2-DOF closed loop): one copy of the arithmetic. */
#ifndef ADBSMC_LAW_ADBSMC_H
#define ADBSMC_LAW_ADBSMC_H

#include "law_common.h"

/* ADBSMC's constants (adbsmc.py's ADBSMC_CONSTANTS packs them in this order) */
#define ADBSMC_CONSTS(V, S)                                                                                        \
    V(exp_E, 2, 0)       /* γ1 − 1, γ2 − 1: the exponents of |e|, |ė| */                                           \
    V(alpha_beta, 2, 0)  /* α, β */                                                                                \
    V(exp_fal, 2, 0)     /* 1 − γ2, a − 1: fal(ė, 2 − γ2, δ), fal(s, a, δ) */                                      \
    V(neg_shape1, 1, 0)  /* −αγ1 (βγ2)⁻¹ */                                                                        \
    V(shape0, 1, 0)      /* (βγ2)⁻¹ */                                                                             \
    V(neg_sigma_c, 1, 0) /* −σ c */                                                                                \
    V(delta, 2, 0)       /* fal's linear zone δ, for ė and s */                                                    \
    S(k)                 /* constant reaching gain */                                                              \
    S(sigma)             /* reaching sign σ (1; −1 the paper's printed sign) */                                    \
    V(eps, 0, 3)         /* leakage ε0, ε1, ε2 */                                                                  \
    V(X_inv, 1, 0)       /* observer gain X⁻¹ */
KC_DECLARE(adbsmc, ADBSMC_CONSTS)

/* the law's buffers and state (aligned; updated) */
typedef struct {
    double *e_de_s; /* [e, ė, s] (3n): e, ė loaded by the caller, s written */
    double *work;   /* 6n: |E|^(γ−1), α sig^γ1(e) β sig^γ2(ė), fal(ė) fal(s) */
    double *K_hat;  /* K̂ (3) */
    double *z;      /* the observer's z (n) */
    double *xi;     /* ξ̂ (n) */
} adbsmc_state;

/* one step's scalars and the torque the plant received over the last period */
typedef struct {
    double dt;       /* the step's period (0 at the first step) */
    long obs_mode;   /* 0 no observer (ξ̂ = 0), 1 observer, 2 observer just started (ξ̂ as is) */
    double decay[3]; /* e^(−ε_i dt) (when dt > 0) */
    kin tau_applied; /* n values */
} adbsmc_step;

/* ADBSMC._law (with its observer), τ − G and the applied torque (io->E unused: st->e_de_s holds [e, ė]);
 * *h_hat = ĥ; returns whether the command is finite */
static inline int adbsmc_core(const adbsmc_consts *c, const law_io *io, const adbsmc_state *st,
                              const adbsmc_step *sp, double *h_hat_out)
{
    const ptrdiff_t n = io->n, n2 = 2 * n;
    const kin dq = k_at(io->X, n), ddq_d = k_at(io->X, 4 * n);
    double *B = st->e_de_s, *W = st->work, *K = st->K_hat, *z = st->z, *xi = st->xi;
    const kmat M = io->M;
    const double dt = sp->dt;
    /* |E|^(γ−1) and α sig^γ1(e), β sig^γ2(ė) (W[0:2n], W[2n:4n]); ‖E‖ */
    double ss = 0.0;
    for (ptrdiff_t i = 0; i < n2; i++) {
        double Ei = B[i];
        double A = pow(fabs(Ei), c->exp_E[i]);
        W[i] = A;
        W[n2 + i] = (Ei * A) * c->alpha_beta[i];
        ss += Ei * Ei;
    }
    const double norm_E = sqrt(ss);
    ss = 0.0;
    for (ptrdiff_t i = 0; i < n; i++) { /* Eq. 20 */
        double s = (B[i] + W[n2 + i]) + W[n2 + n + i];
        B[n2 + i] = s;
        ss += s * s;
    }
    const double norm_s = sqrt(ss);
    double k0 = K[0], k1 = K[1], k2 = K[2];
    if (dt > 0.0) { /* Eq. 27, exact for a frozen input over dt */
        const double d0 = sp->decay[0], d1 = sp->decay[1], d2 = sp->decay[2];
        k0 = k0 * d0 + (1.0 - d0) * norm_s / c->eps[0];
        k1 = k1 * d1 + (1.0 - d1) * (norm_s * norm_E) / c->eps[1];
        k2 = k2 * d2 + (1.0 - d2) * (norm_s * pow(norm_E, 2.0)) / c->eps[2];
        K[0] = k0, K[1] = k1, K[2] = k2;
    }
    const double h_hat = k0 + k1 * norm_E + k2 * pow(norm_E, 2.0); /* Eq. 26 */
    /* observer: r = nle − τ − p, z+ = r + M (M + dt X⁻¹)⁻¹ (z − r), ξ̂ = z + p, p = X⁻¹ q̇ */
    const double *Xinv = c->X_inv;
    if (sp->obs_mode == 1) {
        if (dt > 0.0) {
            double r[KMAXN], w[KMAXN], L[KMAXN * KMAXN];
            int solved = 1;
            for (ptrdiff_t i = 0; i < n; i++) {
                r[i] = (KI(io->nle, i) - KI(sp->tau_applied, i)) - Xinv[i] * KI(dq, i);
                w[i] = z[i] - r[i];
            }
            /* Cholesky of A = M + dt X⁻¹ (lower triangle of the symmetric M), then A w = (z − r) */
            for (ptrdiff_t j = 0; j < n && solved; j++) {
                double d = KM(M, j, j) + dt * Xinv[j];
                for (ptrdiff_t k = 0; k < j; k++)
                    d -= L[j * n + k] * L[j * n + k];
                if (!(d > 0.0)) {
                    solved = 0;
                    break;
                }
                d = sqrt(d);
                L[j * n + j] = d;
                for (ptrdiff_t i = j + 1; i < n; i++) {
                    double v = KM(M, i, j);
                    for (ptrdiff_t k = 0; k < j; k++)
                        v -= L[i * n + k] * L[j * n + k];
                    L[i * n + j] = v / d;
                }
            }
            if (solved) {
                for (ptrdiff_t i = 0; i < n; i++) {
                    double v = w[i];
                    for (ptrdiff_t k = 0; k < i; k++)
                        v -= L[i * n + k] * w[k];
                    w[i] = v / L[i * n + i];
                }
                for (ptrdiff_t i = n - 1; i >= 0; i--) {
                    double v = w[i];
                    for (ptrdiff_t k = i + 1; k < n; k++)
                        v -= L[k * n + i] * w[k];
                    w[i] = v / L[i * n + i];
                }
                for (ptrdiff_t i = 0; i < n; i++) {
                    double acc = 0.0;
                    for (ptrdiff_t j = 0; j < n; j++)
                        acc += KM(M, i, j) * w[j];
                    z[i] = r[i] + acc;
                }
            } else { /* M + dt X⁻¹ not positive definite (a broken model): no estimate, no torque */
                for (ptrdiff_t i = 0; i < n; i++)
                    z[i] = NAN;
            }
        }
        for (ptrdiff_t i = 0; i < n; i++)
            xi[i] = z[i] + Xinv[i] * KI(dq, i);
    } else if (sp->obs_mode == 0) {
        for (ptrdiff_t i = 0; i < n; i++)
            xi[i] = 0.0;
    }
    /* fal(ė, 2−γ2, δ), fal(s, a, δ) on F = [ė, s] (W[4n:6n]) */
    for (ptrdiff_t i = 0; i < n2; i++) {
        double F = B[n + i], af = fabs(F), dl = c->delta[i];
        if (af < dl)
            af = dl;
        W[2 * n2 + i] = F * pow(af, c->exp_fal[i]);
    }
    const double coef_s = -c->sigma * (c->k + h_hat);
    double v[KMAXN];
    for (ptrdiff_t i = 0; i < n; i++) {
        double coef_de = W[i] * c->neg_shape1[i] - c->shape0[i];
        v[i] = ((KI(ddq_d, i) + coef_de * W[2 * n2 + i]) + coef_s * W[2 * n2 + n + i]) + B[n2 + i] * c->neg_sigma_c[i];
    }
    for (ptrdiff_t i = 0; i < n; i++) { /* Eqs. 28-30: M (q̈_d − shaping + τ_adp) + C q̇ + G − ξ̂ */
        double acc = 0.0;
        for (ptrdiff_t j = 0; j < n; j++)
            acc += KM(M, i, j) * v[j];
        io->tau[i] = (acc + KI(io->nle, i)) - xi[i];
    }
    *h_hat_out = h_hat;
    return law_finish(io);
}

#endif

/* T2F-SFOSMC._law in pure C (the reference: adbsmc_ros/core/controllers/t2f_sfosmc.py, the same operations
 * in its order): [e, ė] into a doubled ring, the Grünwald–Letnikov sums, the interval type-2 fuzzy gain,
 * the fractional-order sliding law. */
#ifndef ADBSMC_LAW_T2F_H
#define ADBSMC_LAW_T2F_H

#include "law_common.h"

/* T2F-SFOSMC's constants (t2f_sfosmc.py's T2F_CONSTANTS) */
#define T2F_CONSTS(V, S)                                                                                           \
    V(lambda1, 1, 0)                                                                                               \
    V(lambda2, 1, 0)                                                                                               \
    V(k_s, 1, 0)                                                                                                   \
    S(phi)    /* boundary layer */                                                                                 \
    S(h_mu)   /* h^−μ */                                                                                           \
    V(centres, 0, 3) /* the fuzzy sets' centres (the big one a right shoulder) */                                  \
    S(sigma_lo)      /* the lower membership width */                                                              \
    S(sigma_hi)      /* the upper one */                                                                           \
    V(levels, 0, 3)  /* the gain levels */
KC_DECLARE(t2f, T2F_CONSTS)

/* the Grünwald–Letnikov memory: w_rev (L1 weights, oldest first), hist (2 L1 rows of 2n, the ring doubled),
 * head (0..L1−1, the row this step writes) */
typedef struct {
    kin w_rev;
    ptrdiff_t L1, head;
    double *hist;
} t2f_memory;

/* s, Kf (n each) written */
static inline int t2f_core(const t2f_consts *c, const law_io *io, const t2f_memory *mem, double *s, double *Kf)
{
    const ptrdiff_t n = io->n, m = 2 * n, L1 = mem->L1, head = mem->head;
    double *h = mem->hist;
    for (ptrdiff_t j = 0; j < m; j++) {
        h[head * m + j] = KI(io->E, j);
        h[(head + L1) * m + j] = KI(io->E, j);
    }
    double D[2 * KMAXN];
    for (ptrdiff_t j = 0; j < m; j++)
        D[j] = 0.0;
    for (ptrdiff_t k = 0; k < L1; k++) { /* Σ_j w_j [e, ė](t_{k−j}), oldest first */
        const double wk = KI(mem->w_rev, k), *row = h + (head + 1 + k) * m;
        for (ptrdiff_t j = 0; j < m; j++)
            D[j] += wk * row[j];
    }
    const double phi = c->phi, h_mu = c->h_mu, c0 = c->centres[0], c1 = c->centres[1], c2 = c->centres[2];
    const double two_lo = 2.0 * pow(c->sigma_lo, 2.0), two_hi = 2.0 * pow(c->sigma_hi, 2.0);
    const double l0 = c->levels[0], l1 = c->levels[1], l2 = c->levels[2];
    double v[KMAXN];
    for (ptrdiff_t i = 0; i < n; i++) {
        double e = KI(io->E, i), de = KI(io->E, n + i), De = D[i] * h_mu, Dde = D[n + i] * h_mu;
        double si = (de + c->lambda1[i] * e) + c->lambda2[i] * De;
        s[i] = si;
        double x = fabs(si), d;
        d = (x - c0) * (x - c0); /* numpy's power(·, 2) is a square */
        double f0 = exp(-d / two_lo) + exp(-d / two_hi);
        d = (x - c1) * (x - c1);
        double f1 = exp(-d / two_lo) + exp(-d / two_hi);
        double f2;
        if (x >= c2) { /* the big set is a right shoulder */
            f2 = 2.0;
        } else {
            d = (x - c2) * (x - c2);
            f2 = exp(-d / two_lo) + exp(-d / two_hi);
        }
        double Ki = ((f0 * l0 + f1 * l1) + f2 * l2) / ((f0 + f1) + f2);
        Kf[i] = Ki;
        v[i] = (((KI(io->X, 4 * n + i) - c->lambda1[i] * de) - c->lambda2[i] * Dde) - Ki * law_sat(si / phi))
               - c->k_s[i] * si;
    }
    law_mv_nle(io, v);
    return law_finish(io);
}

#endif

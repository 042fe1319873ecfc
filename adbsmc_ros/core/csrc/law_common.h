/* What every law's core shares (pure C): its inputs and outputs as one struct, the matrix-vector product
 * M v + nle, and the finish (τ − G, the finite check, the applied torque). */
#ifndef ADBSMC_LAW_COMMON_H
#define ADBSMC_LAW_COMMON_H

#include "kmem.h"
#include "kconsts.h"

/* one step's inputs (any alignment) and outputs (aligned) of a law with n joints */
typedef struct {
    ptrdiff_t n;
    kin X;        /* [q, q̇, q_d, q̇_d, q̈_d] (5n) */
    kin E;        /* [e, ė] (2n) */
    kmat M;       /* M(q) (n, n) (unused by the laws without it) */
    kin nle, G;   /* C q̇ + G, G (n each) */
    int rag;      /* the robot adds gravity: out = τ − G */
    double *tau;  /* τ including G (n) */
    double *out;  /* the command (n) */
    double *tau_last; /* τ, only when out is finite (n) */
} law_io;

/* out = τ − G (robot adds gravity) or τ; tau_last = τ only when out is finite; returns whether it is */
static inline int law_finish(const law_io *io)
{
    const ptrdiff_t n = io->n;
    int ok = 1;
    for (ptrdiff_t i = 0; i < n; i++) {
        double v = io->rag ? io->tau[i] - KI(io->G, i) : io->tau[i];
        io->out[i] = v;
        if (!isfinite(v))
            ok = 0;
    }
    if (ok)
        for (ptrdiff_t i = 0; i < n; i++)
            io->tau_last[i] = io->tau[i];
    return ok;
}

/* τ = M v + nle (plain left-to-right sums) */
static inline void law_mv_nle(const law_io *io, const double *v)
{
    const ptrdiff_t n = io->n;
    for (ptrdiff_t i = 0; i < n; i++) {
        double acc = 0.0;
        for (ptrdiff_t j = 0; j < n; j++)
            acc += KM(io->M, i, j) * v[j];
        io->tau[i] = acc + KI(io->nle, i);
    }
}

static inline double law_sat(double x) { return k_clip(x, -1.0, 1.0); }

#endif

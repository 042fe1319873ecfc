/* Pure C (no Python, no numpy) memory access of the kernels' cores: read-only vectors and matrices at any
 * alignment, and the clip every law shares.
 *
 * Read-only arrays (kin, kmat) may sit at any address: the hot messages are numpy views on received CDR
 * bytes, whose float64 values lie at offset 4 mod 8 (adbsmc_ros/ros/cdr.py). A misaligned double load —
 * or even a misaligned double pointer — is undefined behaviour in C, so their values are read with
 * memcpy (KI, KM: one plain load on x86-64 and arm64; the same values, bit for bit). Every array a core
 * writes is one of its caller's preallocated, aligned buffers (a plain double pointer). */
#ifndef ADBSMC_KMEM_H
#define ADBSMC_KMEM_H

#include <math.h>
#include <stddef.h>
#include <string.h>

#define KMAXN 64 /* joints a kernel handles (stack buffers) */

/* a read-only float64 vector at any alignment (p NULL: none); read its values with KI */
typedef struct {
    const char *p;
} kin;

static inline double KI(kin v, ptrdiff_t i)
{
    double x;
    memcpy(&x, v.p + i * (ptrdiff_t)sizeof(double), sizeof x);
    return x;
}

/* the vector from value i on */
static inline kin k_at(kin v, ptrdiff_t i)
{
    kin r = {v.p + i * (ptrdiff_t)sizeof(double)};
    return r;
}

/* an aligned vector as a kin */
static inline kin k_of(const double *p)
{
    kin r = {(const char *)p};
    return r;
}

/* a read-only (n, n) float64 matrix, any strides, any alignment */
typedef struct {
    const char *p;
    ptrdiff_t s0, s1;
} kmat;

static inline double KM_at(kmat m, ptrdiff_t i, ptrdiff_t j)
{
    double x;
    memcpy(&x, m.p + i * m.s0 + j * m.s1, sizeof x);
    return x;
}

#define KM(m, i, j) KM_at((m), (ptrdiff_t)(i), (ptrdiff_t)(j))

static inline double k_clip(double x, double lo, double hi)
{
    /* np.clip / np.maximum then np.minimum: NaN stays NaN */
    if (x < lo)
        x = lo;
    if (x > hi)
        x = hi;
    return x;
}

#endif

/* adbsmc_ros.core._kernels: the compiled control step (docs/speed.md, "The compiled path").
 *
 * Each kernel is the numpy code of its class (the reference: ADBSMC._law, SMC._law, ...) written as
 * loops over the same preallocated buffers, in the same order of operations; sums and matrix-vector
 * products are plain left-to-right loops (numpy's BLAS orders and fuses them its own way), and the
 * observer's (M + dt X^-1)^-1 (z - r) is a Cholesky solve instead of Pinocchio's computeMinverse
 * followed by a product. Built with -ffp-contract=off: no fused multiply-add, IEEE as numpy.
 * test/test_compiled.py holds every kernel to its reference (1e-12 relative, 300 steps). */
#include "_kernels_common.h"
#include "_law_kernels.h"
#include <stdint.h>
#include <string.h>

static inline double sat(double x) { return k_clip(x, -1.0, 1.0); }

static void matvec_add(int n, kmat M, const double *v, kin add, double *out)
{
    for (int i = 0; i < n; i++) {
        double acc = 0.0;
        for (int j = 0; j < n; j++)
            acc += KM(M, i, j) * v[j];
        out[i] = acc + KI(add, i);
    }
}

/* load5(q, dq, q_d, dq_d, ddq_d, X, E) -> 1 loaded, 0 loaded but not finite, -1 not five float64
 * C-contiguous vectors of size n (nothing written: the caller converts them the slow way) */
static PyObject *load5(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 7, "load5"))
        return NULL;
    npy_intp n = k_size(a[5]) / 5;
    if (n <= 0)
        return PyErr_Format(PyExc_TypeError, "load5: X must be a (5, n) float64 array");
    kin in[5];
    for (int k = 0; k < 5; k++) {
        if (k_size1(a[k]) != n)
            return PyLong_FromLong(-1);
        in[k] = k_data(a[k]);
    }
    double *X = k_out(a[5], 5 * n, "X"), *E = k_out(a[6], 2 * n, "E");
    if (!X || !E)
        return NULL;
    int ok = 1;
    for (npy_intp i = 0; i < n; i++) {
        for (int k = 0; k < 5; k++) {
            double v = KI(in[k], i);
            X[k * n + i] = v;
            if (!isfinite(v))
                ok = 0;
        }
        E[i] = KI(in[0], i) - KI(in[2], i);
        E[n + i] = KI(in[1], i) - KI(in[3], i);
    }
    return PyLong_FromLong(ok);
}

/* applied(tau_sent, G, rag, tau_last) -> True, or False when tau_sent is not n finite float64 values
 * (nothing written): tau_last = tau_sent + G (robot adds gravity) or tau_sent */
static PyObject *applied(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 4, "applied"))
        return NULL;
    npy_intp n = k_size(a[3]);
    if (n <= 0)
        return PyErr_Format(PyExc_TypeError, "applied: tau_last must be a float64 vector");
    if (k_size1(a[0]) != n)
        Py_RETURN_FALSE;
    const kin s = k_data(a[0]), G = k_in(a[1], n, "G");
    double *tl = k_out(a[3], n, "tau_last");
    int rag = PyObject_IsTrue(a[2]);
    if (!G.p || !tl || rag < 0)
        return NULL;
    for (npy_intp i = 0; i < n; i++)
        if (!isfinite(KI(s, i)))
            Py_RETURN_FALSE;
    for (npy_intp i = 0; i < n; i++)
        tl[i] = rag ? KI(s, i) + KI(G, i) : KI(s, i);
    Py_RETURN_TRUE;
}

/* adbsmc_law(X, B, W6, M, nle, G, C, K, z, xi, tau_applied, tau_full, out, tau_last,
 *            dt, obs_mode, rag, d0, d1, d2) -> (h_hat, out finite)
 * B = [e, ė, s] (3n; e, ė loaded), W6 = work (6n), C = ADBSMC._compiled_setup's constants:
 * [|E| exponents, α β, fal exponents (2n each), −αγ1/(βγ2), 1/(βγ2), −σ c (n each), δ (2n), k, σ,
 * ε0, ε1, ε2, X⁻¹ (n)], K = K̂ (3, updated), z, xi = observer z, ξ̂ (updated);
 * obs_mode 0: no observer (ξ̂ = 0), 1: observer, 2: observer just started (ξ̂ as is). */
static PyObject *adbsmc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 20, "adbsmc_law"))
        return NULL;
    npy_intp n = k_size(a[4]);
    if (n <= 0 || n > KMAXN)
        return PyErr_Format(PyExc_TypeError, "adbsmc_law: nle must be a float64 vector of 1..%d values", KMAXN);
    kmat M;
    double dt, d0, d1, d2;
    long mode;
    const kin X = k_in(a[0], 5 * n, "X"), nle = k_in(a[4], n, "nle"), G = k_in(a[5], n, "G");
    const kin C = k_in(a[6], 12 * n + 5, "C"), ta = k_in(a[10], n, "tau_applied");
    double *B = k_out(a[1], 3 * n, "B"), *W6 = k_out(a[2], 6 * n, "W6");
    double *K = k_out(a[7], 3, "K"), *z = k_out(a[8], n, "z"), *xi = k_out(a[9], n, "xi");
    double *tau = k_out(a[11], n, "tau_full"), *out = k_out(a[12], n, "out"), *tl = k_out(a[13], n, "tau_last");
    if (!X.p || !B || !W6 || !nle.p || !G.p || !C.p || !K || !z || !xi || !ta.p || !tau || !out || !tl
        || k_mat(a[3], n, &M, "M") || k_double(a[14], &dt) || k_long(a[15], &mode) || k_double(a[17], &d0)
        || k_double(a[18], &d1) || k_double(a[19], &d2))
        return NULL;
    int rag = PyObject_IsTrue(a[16]);
    if (rag < 0)
        return NULL;
    /* the law core reads plain aligned arrays: the inputs (any alignment) copied in, value for value */
    double Xa[5 * KMAXN], nlea[KMAXN], Ga[KMAXN], Ca[12 * KMAXN + 5], taa[KMAXN];
    memcpy(Xa, X.p, (size_t)(5 * n) * sizeof(double));
    memcpy(nlea, nle.p, (size_t)n * sizeof(double));
    memcpy(Ga, G.p, (size_t)n * sizeof(double));
    memcpy(Ca, C.p, (size_t)(12 * n + 5) * sizeof(double));
    memcpy(taa, ta.p, (size_t)n * sizeof(double));
    double h_hat;
    int ok = adbsmc_law_core(n, Xa, B, W6, M, nlea, Ga, Ca, K, z, xi, taa, tau, out, tl, dt, mode, rag, d0, d1, d2,
                             &h_hat);
    return Py_BuildValue("(dN)", h_hat, PyBool_FromLong(ok));
}

/* smc_law(X, E, M, nle, G, C, s, tau_full, out, tau_last, rag) -> finite; C = [Λ, c, K (n each), φ] */
static PyObject *smc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 11, "smc_law"))
        return NULL;
    npy_intp n = k_size(a[3]);
    if (n <= 0 || n > KMAXN)
        return PyErr_Format(PyExc_TypeError, "smc_law: nle must be a float64 vector of 1..%d values", KMAXN);
    kmat M;
    const kin X = k_in(a[0], 5 * n, "X"), E = k_in(a[1], 2 * n, "E"), nle = k_in(a[3], n, "nle");
    const kin G = k_in(a[4], n, "G"), C = k_in(a[5], 3 * n + 1, "C");
    double *s = k_out(a[6], n, "s");
    double *tau = k_out(a[7], n, "tau_full"), *out = k_out(a[8], n, "out"), *tl = k_out(a[9], n, "tau_last");
    if (!X.p || !E.p || !nle.p || !G.p || !C.p || !s || !tau || !out || !tl || k_mat(a[2], n, &M, "M"))
        return NULL;
    int rag = PyObject_IsTrue(a[10]);
    if (rag < 0)
        return NULL;
    const double phi = KI(C, 3 * n);
    double v[KMAXN];
    for (npy_intp i = 0; i < n; i++) {
        double e = KI(E, i), de = KI(E, n + i);
        double si = KI(C, i) * e + de;
        s[i] = si;
        v[i] = ((KI(X, 4 * n + i) - KI(C, i) * de) - KI(C, n + i) * si) - KI(C, 2 * n + i) * sat(si / phi);
    }
    matvec_add((int)n, M, v, nle, tau);
    return PyBool_FromLong(finish((int)n, tau, G, rag, out, tl));
}

/* aismc_law(X, E, M, nle, G, C, integral, s0, K_hat, s_out, K_out, tau_full, out, tau_last, dt, first, rag)
 * -> finite; C = [K_D, K_P, c, γ (n each), φ, σ, dead zone, K_max] */
static PyObject *aismc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 17, "aismc_law"))
        return NULL;
    npy_intp n = k_size(a[3]);
    if (n <= 0 || n > KMAXN)
        return PyErr_Format(PyExc_TypeError, "aismc_law: nle must be a float64 vector of 1..%d values", KMAXN);
    kmat M;
    double dt;
    const kin X = k_in(a[0], 5 * n, "X"), E = k_in(a[1], 2 * n, "E"), nle = k_in(a[3], n, "nle");
    const kin G = k_in(a[4], n, "G"), C = k_in(a[5], 4 * n + 4, "C");
    double *Ig = k_out(a[6], n, "integral"), *s0 = k_out(a[7], n, "s0"), *Kh = k_out(a[8], n, "K_hat");
    double *so = k_out(a[9], n, "s_out"), *Ko = k_out(a[10], n, "K_out");
    double *tau = k_out(a[11], n, "tau_full"), *out = k_out(a[12], n, "out"), *tl = k_out(a[13], n, "tau_last");
    if (!X.p || !E.p || !nle.p || !G.p || !C.p || !Ig || !s0 || !Kh || !so || !Ko || !tau || !out || !tl
        || k_mat(a[2], n, &M, "M") || k_double(a[14], &dt))
        return NULL;
    int first = PyObject_IsTrue(a[15]), rag = PyObject_IsTrue(a[16]);
    if (first < 0 || rag < 0)
        return NULL;
    const npy_intp o = 4 * n;
    const double phi = KI(C, o), sigma = KI(C, o + 1), dead = KI(C, o + 2), kmax = KI(C, o + 3);
    double v[KMAXN];
    for (npy_intp i = 0; i < n; i++) {
        double e = KI(E, i), de = KI(E, n + i), KD = KI(C, i), KP = KI(C, n + i);
        if (first)
            s0[i] = de + KD * e;
        Ig[i] = Ig[i] + e * dt; /* right rectangle rule */
        double si = ((de + KD * e) + KP * Ig[i]) - s0[i];
        if (dt > 0.0) {
            double as = fabs(si);
            double rate = (as <= dead) ? 0.0 : KI(C, 3 * n + i) * as;
            rate = rate - sigma * Kh[i];
            Kh[i] = k_clip(Kh[i] + dt * rate, 0.0, kmax);
        }
        so[i] = si;
        Ko[i] = Kh[i];
        v[i] = (((KI(X, 4 * n + i) - KD * de) - KP * e) - KI(C, 2 * n + i) * si) - Kh[i] * sat(si / phi);
    }
    matvec_add((int)n, M, v, nle, tau);
    return PyBool_FromLong(finish((int)n, tau, G, rag, out, tl));
}

/* t2f_law(X, E, M, nle, G, C, w_rev, hist, head, s, Kf, tau_full, out, tau_last, rag) -> finite:
 * [e, ė] into rows head and head + L + 1 of the doubled ring hist (2(L+1), 2n), the Grünwald–Letnikov
 * sums, the interval type-2 fuzzy gain and the law; C = [λ1, λ2, k_s (n each), φ, h^−μ, centres (3),
 * σ_lo, σ_hi, levels (3)] */
static PyObject *t2f_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 15, "t2f_law"))
        return NULL;
    npy_intp n = k_size(a[3]), L1 = k_size(a[6]);
    if (n <= 0 || n > KMAXN || L1 <= 0)
        return PyErr_Format(PyExc_TypeError, "t2f_law: nle (1..%d values) and w_rev must be float64 vectors", KMAXN);
    kmat M;
    long head;
    const kin X = k_in(a[0], 5 * n, "X"), E = k_in(a[1], 2 * n, "E"), nle = k_in(a[3], n, "nle");
    const kin G = k_in(a[4], n, "G"), C = k_in(a[5], 3 * n + 10, "C"), w = k_in(a[6], L1, "w_rev");
    double *h = k_out(a[7], 2 * L1 * 2 * n, "hist"), *s = k_out(a[9], n, "s"), *Kf = k_out(a[10], n, "Kf");
    double *tau = k_out(a[11], n, "tau_full"), *out = k_out(a[12], n, "out"), *tl = k_out(a[13], n, "tau_last");
    if (!X.p || !E.p || !nle.p || !G.p || !C.p || !w.p || !h || !s || !Kf || !tau || !out || !tl
        || k_mat(a[2], n, &M, "M") || k_long(a[8], &head))
        return NULL;
    if (head < 0 || head >= L1)
        return PyErr_Format(PyExc_ValueError, "t2f_law: head %ld outside 0..%zd", head, (Py_ssize_t)(L1 - 1));
    int rag = PyObject_IsTrue(a[14]);
    if (rag < 0)
        return NULL;
    const npy_intp m = 2 * n, o = 3 * n;
    for (npy_intp j = 0; j < m; j++) {
        h[head * m + j] = KI(E, j);
        h[(head + L1) * m + j] = KI(E, j);
    }
    double D[2 * KMAXN];
    for (npy_intp j = 0; j < m; j++)
        D[j] = 0.0;
    for (npy_intp k = 0; k < L1; k++) { /* Σ_j w_j [e, ė](t_{k−j}), oldest first */
        const double wk = KI(w, k), *row = h + (head + 1 + k) * m;
        for (npy_intp j = 0; j < m; j++)
            D[j] += wk * row[j];
    }
    const double phi = KI(C, o), h_mu = KI(C, o + 1), c0 = KI(C, o + 2), c1 = KI(C, o + 3), c2 = KI(C, o + 4);
    const double two_lo = 2.0 * pow(KI(C, o + 5), 2.0), two_hi = 2.0 * pow(KI(C, o + 6), 2.0);
    const double l0 = KI(C, o + 7), l1 = KI(C, o + 8), l2 = KI(C, o + 9);
    double v[KMAXN];
    for (npy_intp i = 0; i < n; i++) {
        double e = KI(E, i), de = KI(E, n + i), De = D[i] * h_mu, Dde = D[n + i] * h_mu;
        double si = (de + KI(C, i) * e) + KI(C, n + i) * De;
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
        v[i] = (((KI(X, 4 * n + i) - KI(C, i) * de) - KI(C, n + i) * Dde) - Ki * sat(si / phi)) - KI(C, 2 * n + i) * si;
    }
    matvec_add((int)n, M, v, nle, tau);
    return PyBool_FromLong(finish((int)n, tau, G, rag, out, tl));
}

/* impedance_law(X, E, dv_row, nle, G, C, tau_full, out, tau_last, rag) -> finite:
 * τ = −K e − D v + nle with v = q̇ (dv_row 1) or ė (2); C = [K, D (n each)] */
static PyObject *impedance_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 10, "impedance_law"))
        return NULL;
    npy_intp n = k_size(a[3]);
    if (n <= 0)
        return PyErr_Format(PyExc_TypeError, "impedance_law: nle must be a float64 vector");
    long row;
    const kin X = k_in(a[0], 5 * n, "X"), E = k_in(a[1], 2 * n, "E"), nle = k_in(a[3], n, "nle");
    const kin G = k_in(a[4], n, "G"), C = k_in(a[5], 2 * n, "C");
    double *tau = k_out(a[6], n, "tau_full"), *out = k_out(a[7], n, "out"), *tl = k_out(a[8], n, "tau_last");
    if (!X.p || !E.p || !nle.p || !G.p || !C.p || !tau || !out || !tl || k_long(a[2], &row))
        return NULL;
    int rag = PyObject_IsTrue(a[9]);
    if (rag < 0)
        return NULL;
    const kin dv = (row == 1) ? k_at(X, n) : k_at(E, n);
    for (npy_intp i = 0; i < n; i++)
        tau[i] = (-(KI(C, i) * KI(E, i)) - KI(C, n + i) * KI(dv, i)) + KI(nle, i);
    return PyBool_FromLong(finish((int)n, tau, G, rag, out, tl));
}

/* ctpd_law(X, E, M, nle, G, C, tau_full, out, tau_last, rag) -> finite; C = [K_p, K_d (n each)] */
static PyObject *ctpd_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 10, "ctpd_law"))
        return NULL;
    npy_intp n = k_size(a[3]);
    if (n <= 0 || n > KMAXN)
        return PyErr_Format(PyExc_TypeError, "ctpd_law: nle must be a float64 vector of 1..%d values", KMAXN);
    kmat M;
    const kin X = k_in(a[0], 5 * n, "X"), E = k_in(a[1], 2 * n, "E"), nle = k_in(a[3], n, "nle");
    const kin G = k_in(a[4], n, "G"), C = k_in(a[5], 2 * n, "C");
    double *tau = k_out(a[6], n, "tau_full"), *out = k_out(a[7], n, "out"), *tl = k_out(a[8], n, "tau_last");
    if (!X.p || !E.p || !nle.p || !G.p || !C.p || !tau || !out || !tl || k_mat(a[2], n, &M, "M"))
        return NULL;
    int rag = PyObject_IsTrue(a[9]);
    if (rag < 0)
        return NULL;
    double v[KMAXN];
    for (npy_intp i = 0; i < n; i++)
        v[i] = (KI(X, 4 * n + i) - KI(C, n + i) * KI(E, n + i)) - KI(C, i) * KI(E, i);
    matvec_add((int)n, M, v, nle, tau);
    return PyBool_FromLong(finish((int)n, tau, G, rag, out, tl));
}

/* smooth_filter(cmd, a, tau, tau_max or None, max_step) -> limited | clipped << 1 for one running cycle of
 * SmoothStart.filter: cmd copied into the work buffer a, the τ_max clip, then the rate clip, tau (the
 * last output) updated; -2 when cmd is n float64 values not all finite, -1 when it is not n float64
 * values at all (nothing written: the caller's numpy path converts or holds) */
static PyObject *smooth_filter(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "smooth_filter"))
        return NULL;
    npy_intp n = k_size(a[2]);
    if (n <= 0)
        return PyErr_Format(PyExc_TypeError, "smooth_filter: tau must be a float64 vector");
    double ms;
    double *x = k_out(a[1], n, "a"), *tau = k_out(a[2], n, "tau");
    kin tm = {NULL};
    if (!x || !tau || k_double(a[4], &ms))
        return NULL;
    if (a[3] != Py_None && !(tm = k_in(a[3], n, "tau_max")).p)
        return NULL;
    if (k_size1(a[0]) != n)
        return PyLong_FromLong(-1);
    const kin cmd = k_data(a[0]);
    for (npy_intp i = 0; i < n; i++)
        if (!isfinite(KI(cmd, i)))
            return PyLong_FromLong(-2);
    for (npy_intp i = 0; i < n; i++)
        x[i] = KI(cmd, i);
    int limited = 0, clipped = 0;
    if (tm.p) {
        for (npy_intp i = 0; i < n; i++)
            if (fabs(x[i]) > KI(tm, i))
                limited = 1;
        if (limited)
            for (npy_intp i = 0; i < n; i++)
                x[i] = k_clip(x[i], -KI(tm, i), KI(tm, i));
    }
    for (npy_intp i = 0; i < n; i++) {
        x[i] = x[i] - tau[i];
        if (fabs(x[i]) > ms)
            clipped = 1;
    }
    for (npy_intp i = 0; i < n; i++)
        tau[i] = tau[i] + (clipped ? k_clip(x[i], -ms, ms) : x[i]);
    return PyLong_FromLong(limited | (clipped << 1));
}

/* sinusoid(t, C, ramping, r, dr, ddr) -> (q_d, q̇_d, q̈_d), three new arrays: JointSinusoid.__call__ with
 * C = [ω, q0, A, φ, sin φ, A ω, −A ω² (n each)] and the ramp factors r, ṙ, r̈ computed by the caller */
static PyObject *sinusoid(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 6, "sinusoid"))
        return NULL;
    npy_intp m = k_size(a[1]);
    if (m < 7 || (m - 1) % 6)
        return PyErr_Format(PyExc_TypeError, "sinusoid: C must be a float64 vector of 1 + 6n values");
    const npy_intp n = (m - 1) / 6;
    double t, r, dr, ddr;
    const kin C = k_data(a[1]);
    int ramping = PyObject_IsTrue(a[2]);
    if (k_double(a[0], &t) || ramping < 0 || k_double(a[3], &r) || k_double(a[4], &dr) || k_double(a[5], &ddr))
        return NULL;
    npy_intp dims[1] = {n};
    PyObject *oq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    PyObject *odq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    PyObject *oddq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (!oq || !odq || !oddq) {
        Py_XDECREF(oq), Py_XDECREF(odq), Py_XDECREF(oddq);
        return NULL;
    }
    double *q = (double *)PyArray_DATA((PyArrayObject *)oq), *dq = (double *)PyArray_DATA((PyArrayObject *)odq),
           *ddq = (double *)PyArray_DATA((PyArrayObject *)oddq);
    const double w = KI(C, 0);
    const kin q0 = k_at(C, 1), A = k_at(C, 1 + n), phi = k_at(C, 1 + 2 * n), sphi = k_at(C, 1 + 3 * n),
              Aw = k_at(C, 1 + 4 * n), nAw2 = k_at(C, 1 + 5 * n);
    const double wt = w * t;
    for (npy_intp i = 0; i < n; i++) {
        double arg = wt + KI(phi, i), sa = sin(arg);
        double y = KI(A, i) * (sa - KI(sphi, i)), dy = KI(Aw, i) * cos(arg), ddy = KI(nAw2, i) * sa;
        if (ramping) {
            q[i] = KI(q0, i) + r * y;
            dq[i] = dr * y + r * dy;
            ddq[i] = (ddr * y + (2.0 * dr) * dy) + r * ddy;
        } else {
            q[i] = KI(q0, i) + y;
            dq[i] = dy;
            ddq[i] = ddy;
        }
    }
    return Py_BuildValue("(NNN)", oq, odq, oddq);
}

/* two_link(q, dq, P) -> (M, nle, G), new arrays, TwoLinkModel.dynamics's formulas operation for operation
 * (P = [m1, m2, l1, l2, J2, g, l1², l2²], the squares as Python computed them), or None when q, dq are not
 * two float64 values each (the caller's Python path) */
static PyObject *two_link(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "two_link"))
        return NULL;
    const kin P = k_in(a[2], 8, "P");
    if (!P.p)
        return NULL;
    if (k_size1(a[0]) != 2 || k_size1(a[1]) != 2)
        Py_RETURN_NONE;
    double q[2], dq[2], Pa[8]; /* (any alignment: copied in) */
    memcpy(q, PyArray_DATA((PyArrayObject *)a[0]), sizeof q);
    memcpy(dq, PyArray_DATA((PyArrayObject *)a[1]), sizeof dq);
    memcpy(Pa, P.p, sizeof Pa);
    npy_intp d22[2] = {2, 2}, d2[1] = {2};
    PyObject *oM = PyArray_SimpleNew(2, d22, NPY_DOUBLE);
    PyObject *on = PyArray_SimpleNew(1, d2, NPY_DOUBLE);
    PyObject *oG = PyArray_SimpleNew(1, d2, NPY_DOUBLE);
    if (!oM || !on || !oG) {
        Py_XDECREF(oM), Py_XDECREF(on), Py_XDECREF(oG);
        return NULL;
    }
    two_link_core(Pa, q, dq, (double *)PyArray_DATA((PyArrayObject *)oM), (double *)PyArray_DATA((PyArrayObject *)on),
                  (double *)PyArray_DATA((PyArrayObject *)oG));
    return Py_BuildValue("(NNN)", oM, on, oG);
}

/* a float64 vector's data and length from an ndarray (1-D, C-contiguous, any alignment: a view on received
 * CDR bytes) or any object with a one-dimensional contiguous buffer of native C doubles (array.array('d'):
 * a ROS message's field); p NULL when it is neither (no exception: the caller's numpy path converts it) */
static kin k_doubles(PyObject *o, npy_intp *len, Py_buffer *view, int *held)
{
    kin none = {NULL};
    *held = 0;
    if (PyArray_Check(o)) {
        npy_intp m = k_size1(o);
        if (m < 0)
            return none;
        *len = m;
        return k_data(o);
    }
    if (!PyObject_CheckBuffer(o))
        return none;
    if (PyObject_GetBuffer(o, view, PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0) {
        PyErr_Clear();
        return none;
    }
    *held = 1;
    if (view->ndim != 1 || view->itemsize != (Py_ssize_t)sizeof(double) || !view->format
        || strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        *held = 0;
        return none;
    }
    *len = (npy_intp)(view->len / (Py_ssize_t)sizeof(double));
    kin v = {(const char *)view->buf};
    return v;
}

/* gather(position, velocity, idx, qdq) -> 1 gathered and finite, 0 gathered but not all finite, -1 when
 * position or velocity is not a vector of C doubles or an index is out of range (nothing written: the
 * caller's numpy path converts them): qdq[0] = position[idx], qdq[1] = velocity[idx] (np.take) */
static PyObject *gather(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 4, "gather"))
        return NULL;
    PyObject *oi = a[2];
    if (!PyArray_Check(oi) || PyArray_TYPE((PyArrayObject *)oi) != NPY_INTP || PyArray_NDIM((PyArrayObject *)oi) != 1
        || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)oi) || !PyArray_ISALIGNED((PyArrayObject *)oi))
        return PyErr_Format(PyExc_TypeError, "gather: idx must be a one-dimensional intp array");
    npy_intp n = PyArray_SIZE((PyArrayObject *)oi);
    const npy_intp *idx = (const npy_intp *)PyArray_DATA((PyArrayObject *)oi);
    double *out = k_out(a[3], 2 * n, "qdq");
    if (!out)
        return NULL;
    Py_buffer vp, vv;
    int hp, hv;
    npy_intp lp = 0, lv = 0;
    const kin p = k_doubles(a[0], &lp, &vp, &hp);
    if (!p.p)
        return PyLong_FromLong(-1);
    const kin v = k_doubles(a[1], &lv, &vv, &hv);
    long code = 1;
    if (!v.p)
        code = -1;
    for (npy_intp i = 0; code >= 0 && i < n; i++)
        if (idx[i] < 0 || idx[i] >= lp || idx[i] >= lv)
            code = -1;
    if (code > 0) {
        for (npy_intp i = 0; i < n; i++) {
            double x = KI(p, idx[i]), y = KI(v, idx[i]);
            out[i] = x;
            out[n + i] = y;
            if (!isfinite(x) || !isfinite(y))
                code = 0;
        }
    }
    if (hp)
        PyBuffer_Release(&vp);
    if (hv)
        PyBuffer_Release(&vv);
    return PyLong_FromLong(code);
}

/* one value of pack(): 1 a float64 vector of `w` values (*src set), 2 a float (*x set), 3 NaN (None, or the
 * wrong size), -1 anything else (the caller's numpy path) */
static int pack_kind(PyObject *v, npy_intp w, kin *src, double *x)
{
    if (v == NULL || v == Py_None)
        return 3;
    if (PyFloat_Check(v)) {
        *x = PyFloat_AS_DOUBLE(v);
        return w == 1 ? 2 : 3;
    }
    npy_intp m = k_size(v);
    if (m < 0)
        return -1;
    *src = k_data(v);
    return m == w ? 1 : 3;
}

/* pack(out, head, diag, keys, widths) -> True, or False when a value is neither None, a float nor a
 * float64 C-contiguous array, or diag is not a dict (nothing written: the caller's numpy path lays them
 * out): out laid out as the values of the tuple head, then diag[key] for key in keys, segment i
 * `widths[i]` values wide; a missing value, None or one of the wrong size is NaN
 * (ControlLoop._fill_internals) */
static PyObject *pack(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "pack"))
        return NULL;
    PyObject *head = a[1], *diag = a[2], *keys = a[3], *widths = a[4];
    if (!PyTuple_Check(head) || !PyTuple_Check(keys) || !PyTuple_Check(widths)
        || PyTuple_GET_SIZE(widths) != PyTuple_GET_SIZE(head) + PyTuple_GET_SIZE(keys))
        return PyErr_Format(PyExc_TypeError, "pack: head, keys and widths must be tuples, len(widths) = "
                                             "len(head) + len(keys)");
    if (!PyDict_Check(diag)) /* another mapping: the numpy path */
        Py_RETURN_FALSE;
    Py_ssize_t nh = PyTuple_GET_SIZE(head), ns = PyTuple_GET_SIZE(widths);
    npy_intp total = 0;
    for (Py_ssize_t i = 0; i < ns; i++) {
        long w;
        if (k_long(PyTuple_GET_ITEM(widths, i), &w))
            return NULL;
        if (w < 1)
            return PyErr_Format(PyExc_TypeError, "pack: widths must be >= 1");
        total += w;
    }
    double *out = k_out(a[0], total, "out");
    if (!out)
        return NULL;
    for (int pass = 0; pass < 2; pass++) { /* check every value first, then write */
        npy_intp off = 0;
        for (Py_ssize_t i = 0; i < ns; i++) {
            npy_intp w = PyLong_AsSsize_t(PyTuple_GET_ITEM(widths, i));
            PyObject *v = i < nh ? PyTuple_GET_ITEM(head, i) : PyDict_GetItemWithError(diag, PyTuple_GET_ITEM(keys, i - nh));
            if (v == NULL && PyErr_Occurred())
                return NULL;
            kin src = {NULL};
            double x = 0.0;
            int kind = pack_kind(v, w, &src, &x);
            if (kind < 0)
                Py_RETURN_FALSE;
            if (pass == 1) {
                if (kind == 1)
                    for (npy_intp j = 0; j < w; j++)
                        out[off + j] = KI(src, j);
                else if (kind == 2)
                    out[off] = x;
                else
                    for (npy_intp j = 0; j < w; j++)
                        out[off + j] = NAN;
            }
            off += w;
        }
    }
    Py_RETURN_TRUE;
}

/* rows(k, dsts, srcs) -> True, or False (nothing written) when a source is not a float64 C-contiguous
 * vector of its destination's row size or k is outside [0, N): dsts[i][k, :] = srcs[i] for (N, m) float64
 * C-contiguous dsts (the offline runners' recording; a destination that is not one is a TypeError) */
static PyObject *rows(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "rows"))
        return NULL;
    long k;
    if (k_long(a[0], &k))
        return NULL;
    PyObject *dsts = a[1], *srcs = a[2];
    if (!PyTuple_Check(dsts) || !PyTuple_Check(srcs) || PyTuple_GET_SIZE(dsts) != PyTuple_GET_SIZE(srcs))
        return PyErr_Format(PyExc_TypeError, "rows: dsts and srcs must be tuples of one length");
    Py_ssize_t nd = PyTuple_GET_SIZE(dsts);
    for (int pass = 0; pass < 2; pass++) {
        for (Py_ssize_t i = 0; i < nd; i++) {
            PyObject *d = PyTuple_GET_ITEM(dsts, i), *v = PyTuple_GET_ITEM(srcs, i);
            if (pass == 0) {
                if (!PyArray_Check(d) || PyArray_TYPE((PyArrayObject *)d) != NPY_DOUBLE
                    || PyArray_NDIM((PyArrayObject *)d) != 2 || !k_f64((PyArrayObject *)d)
                    || !PyArray_ISALIGNED((PyArrayObject *)d) || !PyArray_ISWRITEABLE((PyArrayObject *)d))
                    return PyErr_Format(PyExc_TypeError, "rows: dsts[%zd] must be a writable 2-D C-contiguous "
                                                         "float64 array", i);
                if (k < 0 || k >= PyArray_DIM((PyArrayObject *)d, 0) || k_size1(v) != PyArray_DIM((PyArrayObject *)d, 1))
                    Py_RETURN_FALSE;
            } else {
                npy_intp m = PyArray_DIM((PyArrayObject *)d, 1);
                double *row = (double *)PyArray_DATA((PyArrayObject *)d) + (npy_intp)k * m;
                const kin x = k_data(v);
                for (npy_intp j = 0; j < m; j++)
                    row[j] = KI(x, j);
            }
        }
    }
    Py_RETURN_TRUE;
}

/* put_diag(block, k, diag, keys, widths) -> True, or False (nothing written) when k is outside [0, N) or
 * diag is not a dict with exactly these keys, each a float (width 0) or a one-dimensional float64
 * C-contiguous array of `width` values: row k of the (N, L) float64 block laid out as the keys in order
 * (InternalsRecorder) */
static PyObject *put_diag(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "put_diag"))
        return NULL;
    PyObject *blk = a[0], *diag = a[2], *keys = a[3], *widths = a[4];
    long k;
    if (k_long(a[1], &k))
        return NULL;
    if (!PyArray_Check(blk) || PyArray_TYPE((PyArrayObject *)blk) != NPY_DOUBLE || PyArray_NDIM((PyArrayObject *)blk) != 2
        || !k_f64((PyArrayObject *)blk) || !PyArray_ISALIGNED((PyArrayObject *)blk)
        || !PyArray_ISWRITEABLE((PyArrayObject *)blk) || !PyTuple_Check(keys) || !PyTuple_Check(widths)
        || PyTuple_GET_SIZE(keys) != PyTuple_GET_SIZE(widths))
        return PyErr_Format(PyExc_TypeError, "put_diag: block must be a writable 2-D C-contiguous float64 array, "
                                             "keys and widths tuples of one length");
    npy_intp N = PyArray_DIM((PyArrayObject *)blk, 0), L = PyArray_DIM((PyArrayObject *)blk, 1);
    Py_ssize_t nk = PyTuple_GET_SIZE(keys);
    if (k < 0 || k >= N || !PyDict_Check(diag) || PyDict_GET_SIZE(diag) != nk)
        Py_RETURN_FALSE;
    double *row = (double *)PyArray_DATA((PyArrayObject *)blk) + (npy_intp)k * L;
    for (int pass = 0; pass < 2; pass++) {
        npy_intp off = 0;
        for (Py_ssize_t i = 0; i < nk; i++) {
            long w;
            if (k_long(PyTuple_GET_ITEM(widths, i), &w))
                return NULL;
            if (w < 0 || off + (w ? w : 1) > L)
                return PyErr_Format(PyExc_TypeError, "put_diag: widths do not fit the block");
            PyObject *v = PyDict_GetItemWithError(diag, PyTuple_GET_ITEM(keys, i));
            if (v == NULL) {
                if (PyErr_Occurred())
                    return NULL;
                Py_RETURN_FALSE;
            }
            if (w == 0) {
                if (!PyFloat_Check(v))
                    Py_RETURN_FALSE;
                if (pass)
                    row[off] = PyFloat_AS_DOUBLE(v);
                off += 1;
            } else {
                if (k_size1(v) != w)
                    Py_RETURN_FALSE;
                if (pass) {
                    const kin x = k_data(v);
                    for (long j = 0; j < w; j++)
                        row[off + j] = KI(x, j);
                }
                off += w;
            }
        }
    }
    Py_RETURN_TRUE;
}

/* ar1(x, w, a, b, out) -> x after the last row: out[i] = x, then x = a x + b w[i], for every row i of the
 * (m, n) float64 arrays w and out (RandomTorque._extend's recursion, the same operations) */
static PyObject *ar1(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "ar1"))
        return NULL;
    npy_intp n = k_size(a[0]);
    double ca, cb;
    if (n <= 0 || k_double(a[2], &ca) || k_double(a[3], &cb))
        return n <= 0 ? PyErr_Format(PyExc_TypeError, "ar1: x must be a float64 vector") : NULL;
    npy_intp m = k_size(a[1]) / n;
    const kin x0 = k_data(a[0]), w = k_in(a[1], m * n, "w");
    double *out = k_out(a[4], m * n, "out");
    if (!w.p || !out)
        return NULL;
    npy_intp dims[1] = {n};
    PyObject *ox = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (!ox)
        return NULL;
    double *x = (double *)PyArray_DATA((PyArrayObject *)ox);
    for (npy_intp j = 0; j < n; j++)
        x[j] = KI(x0, j);
    for (npy_intp i = 0; i < m; i++)
        for (npy_intp j = 0; j < n; j++) {
            out[i * n + j] = x[j];
            x[j] = ca * x[j] + cb * KI(w, i * n + j);
        }
    return ox;
}

/* paper_w(q, k, out): out[i] = [k cos q1 + k cos(q1 + q2), k cos(q1 + q2)] for every row of the (N, 2)
 * float64 q (PaperW.__call__, the same operations and libm's cos, as Python's math.cos) */
static PyObject *paper_w(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "paper_w"))
        return NULL;
    npy_intp m = k_size(a[0]);
    double k;
    if (m < 0 || m % 2 || k_double(a[1], &k))
        return m < 0 || m % 2 ? PyErr_Format(PyExc_TypeError, "paper_w: q must be an (N, 2) float64 array") : NULL;
    const kin q = k_data(a[0]);
    double *out = k_out(a[2], m, "out");
    if (!out)
        return NULL;
    for (npy_intp i = 0; i < m; i += 2) {
        double c1 = cos(KI(q, i)), c12 = cos(KI(q, i) + KI(q, i + 1));
        out[i] = k * c1 + k * c12;
        out[i + 1] = k * c12;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"two_link", (PyCFunction)(void (*)(void))two_link, METH_FASTCALL, "TwoLinkModel.dynamics"},
    {"sinusoid", (PyCFunction)(void (*)(void))sinusoid, METH_FASTCALL, "JointSinusoid's three arrays"},
    {"load5", (PyCFunction)(void (*)(void))load5, METH_FASTCALL, "the five inputs into the block, [e, ė]"},
    {"applied", (PyCFunction)(void (*)(void))applied, METH_FASTCALL, "set_applied_torque's update"},
    {"adbsmc_law", (PyCFunction)(void (*)(void))adbsmc_law, METH_FASTCALL, "ADBSMC with its observer"},
    {"smc_law", (PyCFunction)(void (*)(void))smc_law, METH_FASTCALL, "SMC"},
    {"aismc_law", (PyCFunction)(void (*)(void))aismc_law, METH_FASTCALL, "AISMC"},
    {"t2f_law", (PyCFunction)(void (*)(void))t2f_law, METH_FASTCALL, "T2F-SFOSMC"},
    {"impedance_law", (PyCFunction)(void (*)(void))impedance_law, METH_FASTCALL, "joint impedance"},
    {"ctpd_law", (PyCFunction)(void (*)(void))ctpd_law, METH_FASTCALL, "computed-torque PD"},
    {"smooth_filter", (PyCFunction)(void (*)(void))smooth_filter, METH_FASTCALL, "SmoothStart's running cycle"},
    {"gather", (PyCFunction)(void (*)(void))gather, METH_FASTCALL, "a state's q, dq by index, and their finiteness"},
    {"pack", (PyCFunction)(void (*)(void))pack, METH_FASTCALL, "ControlLoop's internals laid out"},
    {"rows", (PyCFunction)(void (*)(void))rows, METH_FASTCALL, "vectors into row k of arrays (recording)"},
    {"put_diag", (PyCFunction)(void (*)(void))put_diag, METH_FASTCALL, "InternalsRecorder's row k"},
    {"ar1", (PyCFunction)(void (*)(void))ar1, METH_FASTCALL, "RandomTorque's recursion"},
    {"paper_w", (PyCFunction)(void (*)(void))paper_w, METH_FASTCALL, "PaperW at every row of q"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_kernels", "compiled control-step kernels (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

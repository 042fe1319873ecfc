/* adbsmc_ros.core._kernels: the bindings of the controllers' step and of the laws. Each parses and checks
 * its arguments (kpy.h: a wrong array is a TypeError naming it) and calls its law's pure C core
 * (law_*.h); no arithmetic here. test/unit/core/test_compiled.py holds every law to its numpy reference. */
#include "bindings.h"
#include "law_adbsmc.h"
#include "law_aismc.h"
#include "law_ctpd.h"
#include "law_impedance.h"
#include "law_smc.h"
#include "law_t2f.h"

#define K_CONSTS_CAP (16 * KMAXN + 16) /* an unaligned constants vector is copied (k_consts) */

/* load5(q, dq, q_d, dq_d, ddq_d, X, E) -> 1 loaded, 0 loaded but not finite, -1 not five float64
 * C-contiguous vectors of size n (nothing written: the caller converts them the slow way) */
PyObject *load5(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
PyObject *applied(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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

/* n from nle (a[i_nle]): 1..KMAXN float64 values (else a TypeError) */
static npy_intp law_n(PyObject *nle, const char *fn, int bounded)
{
    npy_intp n = k_size(nle);
    if (n <= 0 || (bounded && n > KMAXN)) {
        if (bounded)
            PyErr_Format(PyExc_TypeError, "%s: nle must be a float64 vector of 1..%d values", fn, KMAXN);
        else
            PyErr_Format(PyExc_TypeError, "%s: nle must be a float64 vector", fn);
        return -1;
    }
    return n;
}

/* the common arguments of a law: X, E (E_at < 0: none), M (M_at < 0: none), nle, G, tau_full, out,
 * tau_last (3 consecutive from out_at), rag; 0, or -1 with an exception set */
static int law_args(law_io *io, npy_intp n, PyObject *const *a, int X_at, int E_at, int M_at, int nle_at,
                    int out_at, int rag_at)
{
    io->n = n;
    io->X = k_in(a[X_at], 5 * n, "X");
    if (E_at >= 0)
        io->E = k_in(a[E_at], 2 * n, "E");
    io->nle = k_in(a[nle_at], n, "nle");
    io->G = k_in(a[nle_at + 1], n, "G");
    io->tau = k_out(a[out_at], n, "tau_full");
    io->out = k_out(a[out_at + 1], n, "out");
    io->tau_last = k_out(a[out_at + 2], n, "tau_last");
    if (!io->X.p || (E_at >= 0 && !io->E.p) || !io->nle.p || !io->G.p || !io->tau || !io->out || !io->tau_last)
        return -1;
    if (M_at >= 0 && k_mat(a[M_at], n, &io->M, "M"))
        return -1;
    io->rag = PyObject_IsTrue(a[rag_at]);
    return io->rag < 0 ? -1 : 0;
}

/* adbsmc_law(X, e_de_s, work, M, nle, G, C, K, z, xi, tau_applied, tau_full, out, tau_last,
 *            dt, obs_mode, rag, d0, d1, d2) -> (h_hat, out finite)
 * e_de_s = [e, ė, s] (3n; e, ė loaded), work (6n), C = ADBSMC_CONSTS (law_adbsmc.h), K = K̂ (3, updated),
 * z, xi = observer z, ξ̂ (updated); obs_mode 0: no observer, 1: observer, 2: observer just started;
 * d0..d2 = e^(−ε_i dt) */
PyObject *adbsmc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 20, "adbsmc_law"))
        return NULL;
    npy_intp n = law_n(a[4], "adbsmc_law", 1);
    if (n < 0)
        return NULL;
    law_io io = {0};
    adbsmc_state st;
    adbsmc_step sp;
    double cbuf[K_CONSTS_CAP];
    const kin X = k_in(a[0], 5 * n, "X");
    if (!X.p)
        return NULL;
    st.e_de_s = k_out(a[1], 3 * n, "e_de_s"), st.work = k_out(a[2], 6 * n, "work");
    if (!st.e_de_s || !st.work || k_mat(a[3], n, &io.M, "M"))
        return NULL;
    io.nle = k_in(a[4], n, "nle"), io.G = k_in(a[5], n, "G");
    if (!io.nle.p || !io.G.p)
        return NULL;
    const double *C = k_consts(a[6], adbsmc_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    if (!C)
        return NULL;
    st.K_hat = k_out(a[7], 3, "K"), st.z = k_out(a[8], n, "z"), st.xi = k_out(a[9], n, "xi");
    sp.tau_applied = k_in(a[10], n, "tau_applied");
    io.tau = k_out(a[11], n, "tau_full"), io.out = k_out(a[12], n, "out"), io.tau_last = k_out(a[13], n, "tau_last");
    if (!st.K_hat || !st.z || !st.xi || !sp.tau_applied.p || !io.tau || !io.out || !io.tau_last
        || k_double(a[14], &sp.dt) || k_long(a[15], &sp.obs_mode) || k_double(a[17], &sp.decay[0])
        || k_double(a[18], &sp.decay[1]) || k_double(a[19], &sp.decay[2]))
        return NULL;
    io.n = n, io.X = X;
    io.rag = PyObject_IsTrue(a[16]);
    if (io.rag < 0)
        return NULL;
    adbsmc_consts c;
    adbsmc_consts_bind(&c, C, n);
    double h_hat;
    int ok = adbsmc_core(&c, &io, &st, &sp, &h_hat);
    return Py_BuildValue("(dN)", h_hat, PyBool_FromLong(ok));
}

/* smc_law(X, E, M, nle, G, C, s, tau_full, out, tau_last, rag) -> finite; C = SMC_CONSTS (law_smc.h) */
PyObject *smc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 11, "smc_law"))
        return NULL;
    npy_intp n = law_n(a[3], "smc_law", 1);
    law_io io = {0};
    double cbuf[K_CONSTS_CAP];
    if (n < 0 || law_args(&io, n, a, 0, 1, 2, 3, 7, 10))
        return NULL;
    const double *C = k_consts(a[5], smc_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    double *s = k_out(a[6], n, "s");
    if (!C || !s)
        return NULL;
    smc_consts c;
    smc_consts_bind(&c, C, n);
    return PyBool_FromLong(smc_core(&c, &io, s));
}

/* aismc_law(X, E, M, nle, G, C, integral, s0, K_hat, s_out, K_out, tau_full, out, tau_last, dt, first, rag)
 * -> finite; C = AISMC_CONSTS (law_aismc.h) */
PyObject *aismc_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 17, "aismc_law"))
        return NULL;
    npy_intp n = law_n(a[3], "aismc_law", 1);
    law_io io = {0};
    double cbuf[K_CONSTS_CAP], dt;
    if (n < 0 || law_args(&io, n, a, 0, 1, 2, 3, 11, 16))
        return NULL;
    const double *C = k_consts(a[5], aismc_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    aismc_state st = {k_out(a[6], n, "integral"), k_out(a[7], n, "s0"), k_out(a[8], n, "K_hat"),
                      k_out(a[9], n, "s_out"), k_out(a[10], n, "K_out")};
    if (!C || !st.integral || !st.s0 || !st.K_hat || !st.s_out || !st.K_out || k_double(a[14], &dt))
        return NULL;
    int first = PyObject_IsTrue(a[15]);
    if (first < 0)
        return NULL;
    aismc_consts c;
    aismc_consts_bind(&c, C, n);
    return PyBool_FromLong(aismc_core(&c, &io, &st, dt, first));
}

/* t2f_law(X, E, M, nle, G, C, w_rev, hist, head, s, Kf, tau_full, out, tau_last, rag) -> finite:
 * hist the doubled ring (2(L+1), 2n), head its row for this step; C = T2F_CONSTS (law_t2f.h) */
PyObject *t2f_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 15, "t2f_law"))
        return NULL;
    npy_intp n = k_size(a[3]), L1 = k_size(a[6]);
    if (n <= 0 || n > KMAXN || L1 <= 0)
        return PyErr_Format(PyExc_TypeError, "t2f_law: nle (1..%d values) and w_rev must be float64 vectors", KMAXN);
    law_io io = {0};
    double cbuf[K_CONSTS_CAP];
    long head;
    if (law_args(&io, n, a, 0, 1, 2, 3, 11, 14))
        return NULL;
    const double *C = k_consts(a[5], t2f_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    t2f_memory mem = {k_in(a[6], L1, "w_rev"), L1, 0, k_out(a[7], 2 * L1 * 2 * n, "hist")};
    double *s = k_out(a[9], n, "s"), *Kf = k_out(a[10], n, "Kf");
    if (!C || !mem.w_rev.p || !mem.hist || !s || !Kf || k_long(a[8], &head))
        return NULL;
    if (head < 0 || head >= L1)
        return PyErr_Format(PyExc_ValueError, "t2f_law: head %ld outside 0..%zd", head, (Py_ssize_t)(L1 - 1));
    mem.head = head;
    t2f_consts c;
    t2f_consts_bind(&c, C, n);
    return PyBool_FromLong(t2f_core(&c, &io, &mem, s, Kf));
}

/* impedance_law(X, E, dv_row, nle, G, C, tau_full, out, tau_last, rag) -> finite: v = q̇ (dv_row 1) or
 * ė (2); C = IMPEDANCE_CONSTS (law_impedance.h) */
PyObject *impedance_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 10, "impedance_law"))
        return NULL;
    npy_intp n = law_n(a[3], "impedance_law", 0);
    law_io io = {0};
    double cbuf[K_CONSTS_CAP];
    long row;
    if (n < 0 || law_args(&io, n, a, 0, 1, -1, 3, 6, 9))
        return NULL;
    const double *C = k_consts(a[5], impedance_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    if (!C || k_long(a[2], &row))
        return NULL;
    impedance_consts c;
    impedance_consts_bind(&c, C, n);
    return PyBool_FromLong(impedance_core(&c, &io, row == 1 ? k_at(io.X, n) : k_at(io.E, n)));
}

/* ctpd_law(X, E, M, nle, G, C, tau_full, out, tau_last, rag) -> finite; C = CTPD_CONSTS (law_ctpd.h) */
PyObject *ctpd_law(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 10, "ctpd_law"))
        return NULL;
    npy_intp n = law_n(a[3], "ctpd_law", 1);
    law_io io = {0};
    double cbuf[K_CONSTS_CAP];
    if (n < 0 || law_args(&io, n, a, 0, 1, 2, 3, 6, 9))
        return NULL;
    const double *C = k_consts(a[5], ctpd_consts_size(n), "C", cbuf, K_CONSTS_CAP);
    if (!C)
        return NULL;
    ctpd_consts c;
    ctpd_consts_bind(&c, C, n);
    return PyBool_FromLong(ctpd_core(&c, &io));
}

/* adbsmc_ros.core._kernels: the bindings of the models, references and disturbances — TwoLinkModel.dynamics
 * (twolink.h); SmoothStart's running cycle, JointSinusoid, RandomTorque's recursion, PaperW (signals.h) —
 * each the numpy / scalar Python code of its class in the same order of operations (test/unit/core/test_compiled.py). */
#include "bindings.h"
#include "signals.h"
#include "twolink.h"

/* smooth_filter(cmd, a, tau, tau_max or None, max_step) -> limited | clipped << 1 for one running cycle of
 * SmoothStart.filter: cmd copied into the work buffer a, the τ_max clip, then the rate clip, tau (the
 * last output) updated; -2 when cmd is n float64 values not all finite, -1 when it is not n float64
 * values at all (nothing written: the caller's numpy path converts or holds) */
PyObject *smooth_filter(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
    return PyLong_FromLong(smooth_filter_core(n, cmd, tm, ms, x, tau));
}

/* sinusoid(t, C, ramping, r, dr, ddr) -> (q_d, q̇_d, q̈_d), three new arrays: JointSinusoid.__call__ with
 * C = SINUSOID_CONSTS (signals.h) and the ramp factors r, ṙ, r̈ computed by the caller */
PyObject *sinusoid(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 6, "sinusoid"))
        return NULL;
    npy_intp m = k_size(a[1]);
    if (m < 7 || (m - 1) % 6)
        return PyErr_Format(PyExc_TypeError, "sinusoid: C must be a float64 vector of 1 + 6n values");
    const npy_intp n = (m - 1) / 6;
    double t, Cbuf[6 * KMAXN + 1];
    sinusoid_ramp rp;
    const double *Cv = k_consts(a[1], sinusoid_consts_size(n), "C", Cbuf, 6 * KMAXN + 1);
    rp.ramping = PyObject_IsTrue(a[2]);
    if (!Cv || k_double(a[0], &t) || rp.ramping < 0 || k_double(a[3], &rp.r) || k_double(a[4], &rp.dr)
        || k_double(a[5], &rp.ddr))
        return NULL;
    npy_intp dims[1] = {n};
    PyObject *oq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    PyObject *odq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    PyObject *oddq = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (!oq || !odq || !oddq) {
        Py_XDECREF(oq), Py_XDECREF(odq), Py_XDECREF(oddq);
        return NULL;
    }
    sinusoid_consts c;
    sinusoid_consts_bind(&c, Cv, n);
    sinusoid_core(&c, n, t, &rp, (double *)PyArray_DATA((PyArrayObject *)oq), (double *)PyArray_DATA((PyArrayObject *)odq),
                  (double *)PyArray_DATA((PyArrayObject *)oddq));
    return Py_BuildValue("(NNN)", oq, odq, oddq);
}

/* two_link(q, dq, P) -> (M, nle, G), new arrays, TwoLinkModel.dynamics (twolink.h; P = TWOLINK_CONSTS as
 * TwoLinkModel.kernel_terms packs them), or None when q, dq are not two float64 values each (the caller's
 * Python path) */
PyObject *two_link(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "two_link"))
        return NULL;
    double Pbuf[8];
    const double *P = k_consts(a[2], twolink_consts_size(0), "P", Pbuf, 8);
    if (!P)
        return NULL;
    if (k_size1(a[0]) != 2 || k_size1(a[1]) != 2)
        Py_RETURN_NONE;
    double q[2], dq[2]; /* (any alignment: copied in) */
    memcpy(q, PyArray_DATA((PyArrayObject *)a[0]), sizeof q);
    memcpy(dq, PyArray_DATA((PyArrayObject *)a[1]), sizeof dq);
    npy_intp d22[2] = {2, 2}, d2[1] = {2};
    PyObject *oM = PyArray_SimpleNew(2, d22, NPY_DOUBLE);
    PyObject *on = PyArray_SimpleNew(1, d2, NPY_DOUBLE);
    PyObject *oG = PyArray_SimpleNew(1, d2, NPY_DOUBLE);
    if (!oM || !on || !oG) {
        Py_XDECREF(oM), Py_XDECREF(on), Py_XDECREF(oG);
        return NULL;
    }
    twolink_consts c;
    twolink_consts_bind(&c, P, 0);
    twolink_dynamics(&c, q, dq, (double *)PyArray_DATA((PyArrayObject *)oM), (double *)PyArray_DATA((PyArrayObject *)on),
                     (double *)PyArray_DATA((PyArrayObject *)oG));
    return Py_BuildValue("(NNN)", oM, on, oG);
}

/* ar1(x, w, a, b, out) -> x after the last row: out[i] = x, then x = a x + b w[i], for every row i of the
 * (m, n) float64 arrays w and out (RandomTorque._extend's recursion, the same operations) */
PyObject *ar1(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
    ar1_core(m, n, ca, cb, w, x, out);
    return ox;
}

/* paper_w(q, k, out): out[i] = [k cos q1 + k cos(q1 + q2), k cos(q1 + q2)] for every row of the (N, 2)
 * float64 q (PaperW.__call__, the same operations and libm's cos, as Python's math.cos) */
PyObject *paper_w(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
    paper_w_core(m, k, q, out);
    Py_RETURN_NONE;
}


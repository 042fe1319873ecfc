/* adbsmc_ros.core._kernels: the marshalling — a received state's q, q̇ gathered by index, the control loop's
 * internals laid out, recording rows and the internals recorder's rows (no law; test/unit/core/test_compiled.py
 * holds each to the numpy code it replaces). */
#include "bindings.h"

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
PyObject *gather(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
PyObject *pack(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
PyObject *rows(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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
PyObject *put_diag(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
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


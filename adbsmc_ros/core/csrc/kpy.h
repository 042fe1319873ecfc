/* The bindings' side of the C kernels (every extension's argument parsing): checks of float64 numpy
 * arrays and scalars, and the export of a kernel's constants layout. Only binding files include it; the
 * cores (kmem.h, the law and plant headers) are pure C.
 *
 * A read-only argument (k_in, k_mat) may sit at any alignment (kmem.h); every array a kernel writes
 * (k_out) is one of its caller's preallocated numpy buffers and must be aligned. A wrong array (dtype,
 * byte order, layout, size, read-only output) is a TypeError naming the argument, never a read or write
 * out of bounds. */
#ifndef ADBSMC_KPY_H
#define ADBSMC_KPY_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#ifdef K_ARRAY_API /* an extension of several files (setup.py defines it): one numpy C API table, the module file's */
#define PY_ARRAY_UNIQUE_SYMBOL K_ARRAY_API
#ifndef K_MODULE_TU
#define NO_IMPORT_ARRAY
#endif
#endif
#include <numpy/arrayobject.h>
#include "kmem.h"
#include "kconsts.h"

/* native-endian float64, C-contiguous (any alignment) */
static inline int k_f64(PyArrayObject *a)
{
    return PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISNOTSWAPPED(a) && PyArray_IS_C_CONTIGUOUS(a);
}

/* a writable output: float64, C-contiguous, aligned, exactly `size` values */
static inline double *k_out(PyObject *o, npy_intp size, const char *name)
{
    if (!PyArray_Check(o) || !k_f64((PyArrayObject *)o) || !PyArray_ISALIGNED((PyArrayObject *)o)
        || PyArray_SIZE((PyArrayObject *)o) != size || !PyArray_ISWRITEABLE((PyArrayObject *)o)) {
        PyErr_Format(PyExc_TypeError, "%s must be a writable, aligned C-contiguous float64 array of %zd values",
                     name, (Py_ssize_t)size);
        return NULL;
    }
    return (double *)PyArray_DATA((PyArrayObject *)o);
}

/* a read-only input: float64, C-contiguous, any alignment, exactly `size` values (p NULL on error) */
static inline kin k_in(PyObject *o, npy_intp size, const char *name)
{
    kin v = {NULL};
    if (!PyArray_Check(o) || !k_f64((PyArrayObject *)o) || PyArray_SIZE((PyArrayObject *)o) != size) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous float64 array of %zd values", name, (Py_ssize_t)size);
        return v;
    }
    v.p = (const char *)PyArray_DATA((PyArrayObject *)o);
    return v;
}

/* a kernel's packed constants (k_in's checks) as an aligned pointer for its T_consts_bind: the array's own
 * values when aligned, else copied into buf (cap values; the same values, bit for bit); NULL on error */
static inline const double *k_consts(PyObject *o, npy_intp size, const char *name, double *buf, npy_intp cap)
{
    const kin v = k_in(o, size, name);
    if (!v.p)
        return NULL;
    if (PyArray_ISALIGNED((PyArrayObject *)o))
        return (const double *)PyArray_DATA((PyArrayObject *)o);
    if (size > cap) {
        PyErr_Format(PyExc_TypeError, "%s: an unaligned array of %zd values (at most %zd)", name, (Py_ssize_t)size,
                     (Py_ssize_t)cap);
        return NULL;
    }
    memcpy(buf, v.p, (size_t)size * sizeof(double));
    return buf;
}

/* the values of an array k_size or k_size1 accepted (as an input) */
static inline kin k_data(PyObject *o)
{
    kin v = {(const char *)PyArray_DATA((PyArrayObject *)o)};
    return v;
}

/* the size of a float64 C-contiguous vector, any alignment (or -1) */
static inline npy_intp k_size(PyObject *o)
{
    if (!PyArray_Check(o) || !k_f64((PyArrayObject *)o))
        return -1;
    return PyArray_SIZE((PyArrayObject *)o);
}

/* the size of a one-dimensional float64 C-contiguous vector, any alignment (or -1) */
static inline npy_intp k_size1(PyObject *o)
{
    if (!PyArray_Check(o) || PyArray_NDIM((PyArrayObject *)o) != 1)
        return -1;
    return k_size(o);
}

/* a read-only (n, n) float64 matrix, any strides, any alignment */
static inline int k_mat(PyObject *o, npy_intp n, kmat *m, const char *name)
{
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_DOUBLE
        || !PyArray_ISNOTSWAPPED((PyArrayObject *)o) || PyArray_NDIM((PyArrayObject *)o) != 2
        || PyArray_DIM((PyArrayObject *)o, 0) != n || PyArray_DIM((PyArrayObject *)o, 1) != n) {
        PyErr_Format(PyExc_TypeError, "%s must be a (%zd, %zd) float64 array", name, (Py_ssize_t)n, (Py_ssize_t)n);
        return -1;
    }
    PyArrayObject *a = (PyArrayObject *)o;
    m->p = (const char *)PyArray_DATA(a);
    m->s0 = PyArray_STRIDE(a, 0);
    m->s1 = PyArray_STRIDE(a, 1);
    return 0;
}

static inline int k_nargs(Py_ssize_t nargs, Py_ssize_t want, const char *fn)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments, got %zd", fn, want, nargs);
        return -1;
    }
    return 0;
}

/* a Python float or int as double (error: -1.0 with an exception set) */
static inline int k_double(PyObject *o, double *x)
{
    *x = PyFloat_AsDouble(o);
    return (*x == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static inline int k_long(PyObject *o, long *x)
{
    *x = PyLong_AsLong(o);
    return (*x == -1 && PyErr_Occurred()) ? -1 : 0;
}

/* -- the constants layouts, for the test that holds the Python tables to them ------------------------- */

typedef struct {
    const char *kernel;
    const kc_row *rows;
    size_t count;
} kc_table;

#define KC_TABLE(kernel, T) {kernel, T##_consts_rows, KC_NROWS(T)}

/* _layout(kernel, n) -> ((name, offset, size), ...): the kernel's constants struct laid out for n joints,
 * from the X-macro list its struct is declared from (tables: the module's kernels, NULL-terminated) */
static inline PyObject *k_layout(const kc_table *tables, PyObject *const *a, Py_ssize_t nargs)
{
    long n;
    if (k_nargs(nargs, 2, "_layout") || k_long(a[1], &n))
        return NULL;
    const char *kernel = PyUnicode_AsUTF8(a[0]);
    if (!kernel)
        return NULL;
    for (const kc_table *t = tables; t->kernel; t++) {
        if (strcmp(t->kernel, kernel) != 0)
            continue;
        PyObject *out = PyTuple_New((Py_ssize_t)t->count);
        if (!out)
            return NULL;
        long off = 0;
        for (size_t i = 0; i < t->count; i++) {
            long size = t->rows[i].per_joint * n + t->rows[i].fixed;
            PyObject *row = Py_BuildValue("(sll)", t->rows[i].name, off, size);
            if (!row) {
                Py_DECREF(out);
                return NULL;
            }
            PyTuple_SET_ITEM(out, (Py_ssize_t)i, row);
            off += size;
        }
        return out;
    }
    return PyErr_Format(PyExc_KeyError, "_layout: no kernel %s", kernel);
}

#endif

/* Shared helpers of the C kernels (adbsmc_ros.core._kernels, adbsmc_ros.fci._fci_kernels,
 * sim_bridge._plant_kernels): argument checks for float64 numpy arrays and scalars.
 *
 * Read-only arrays (kin, kmat) may sit at any address: the hot messages are numpy views on received CDR
 * bytes, whose float64 values lie at offset 4 mod 8 (adbsmc_ros/ros/cdr.py). A misaligned double load —
 * or even a misaligned double pointer — is undefined behaviour in C, so their values are read with
 * memcpy (KI, KM: one plain load on x86-64 and arm64; the same values, bit for bit). Every array a
 * kernel writes (k_out) is one of its caller's preallocated numpy buffers and must be aligned.
 * A wrong array (dtype, byte order, layout, size, read-only output) is a TypeError naming the argument,
 * never a read or write out of bounds. */
#ifndef ADBSMC_KERNELS_COMMON_H
#define ADBSMC_KERNELS_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <string.h>

#define KMAXN 64 /* joints a kernel handles (stack buffers) */

/* a read-only float64 vector at any alignment (p NULL: none); read its values with KI */
typedef struct {
    const char *p;
} kin;

static inline double KI(kin v, npy_intp i)
{
    double x;
    memcpy(&x, v.p + i * (npy_intp)sizeof(double), sizeof x);
    return x;
}

/* the vector from value i on */
static inline kin k_at(kin v, npy_intp i)
{
    kin r = {v.p + i * (npy_intp)sizeof(double)};
    return r;
}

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
typedef struct {
    const char *p;
    npy_intp s0, s1;
} kmat;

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

static inline double KM_at(kmat m, npy_intp i, npy_intp j)
{
    double x;
    memcpy(&x, m.p + i * m.s0 + j * m.s1, sizeof x);
    return x;
}

#define KM(m, i, j) KM_at((m), (npy_intp)(i), (npy_intp)(j))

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

/* Shared helpers of the C kernels (adbsmc_ros.core._kernels, adbsmc_ros.fci._fci_kernels,
 * sim_bridge._plant_kernels): argument checks for float64 numpy arrays and scalars.
 * Every array a kernel writes is one of its caller's preallocated buffers; a wrong array (dtype,
 * layout, size, read-only) is a TypeError naming the argument, never a write out of bounds. */
#ifndef ADBSMC_KERNELS_COMMON_H
#define ADBSMC_KERNELS_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>

#define KMAXN 64 /* joints a kernel handles (stack buffers) */

/* float64, C-contiguous, aligned, exactly `size` values (writable when `w`) */
static inline double *k_vec(PyObject *o, npy_intp size, int w, const char *name)
{
    if (!PyArray_Check(o)) {
        PyErr_Format(PyExc_TypeError, "%s must be a float64 array", name);
        return NULL;
    }
    PyArrayObject *a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISALIGNED(a)
        || PyArray_SIZE(a) != size || (w && !PyArray_ISWRITEABLE(a))) {
        PyErr_Format(PyExc_TypeError, "%s must be a %s C-contiguous float64 array of %zd values", name,
                     w ? "writable" : "", (Py_ssize_t)size);
        return NULL;
    }
    return (double *)PyArray_DATA(a);
}

/* the size of a float64 C-contiguous vector (or -1) */
static inline npy_intp k_size(PyObject *o)
{
    if (!PyArray_Check(o))
        return -1;
    PyArrayObject *a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISALIGNED(a))
        return -1;
    return PyArray_SIZE(a);
}

/* the size of a one-dimensional float64 C-contiguous vector (or -1) */
static inline npy_intp k_size1(PyObject *o)
{
    if (!PyArray_Check(o) || PyArray_NDIM((PyArrayObject *)o) != 1)
        return -1;
    return k_size(o);
}

/* a read-only (n, n) float64 matrix, any strides */
typedef struct {
    const char *p;
    npy_intp s0, s1;
} kmat;

static inline int k_mat(PyObject *o, npy_intp n, kmat *m, const char *name)
{
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_DOUBLE || PyArray_NDIM((PyArrayObject *)o) != 2
        || PyArray_DIM((PyArrayObject *)o, 0) != n || PyArray_DIM((PyArrayObject *)o, 1) != n
        || !PyArray_ISALIGNED((PyArrayObject *)o)) {
        PyErr_Format(PyExc_TypeError, "%s must be a (%zd, %zd) float64 array", name, (Py_ssize_t)n, (Py_ssize_t)n);
        return -1;
    }
    PyArrayObject *a = (PyArrayObject *)o;
    m->p = (const char *)PyArray_DATA(a);
    m->s0 = PyArray_STRIDE(a, 0);
    m->s1 = PyArray_STRIDE(a, 1);
    return 0;
}

#define KM(m, i, j) (*(const double *)((m).p + (npy_intp)(i) * (m).s0 + (npy_intp)(j) * (m).s1))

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

/* adbsmc_ros.fci._fci_kernels: FciRules.cycle's running cycle compiled (docs/speed.md, "The compiled path"):
 * the binding of csrc/fci_move.h (its arithmetic and its constants struct).
 *
 * move(command, q, dq, tau_ext_hat, wrench_ext_hat, tau_sent, tau_d, contact, c_contact, K, reflex,
 *      rate_limiter) returns
 *   -1  when the cycle is not fci_move_core's case (no command, a command that is not 7 finite float64
 *       values, q / dq / the estimates not float64 vectors of 7 / 6 values): nothing written, the
 *       caller's numpy path runs the cycle;
 *   else fci_move_core's bit set. K = FCI_CONSTS (fci_move.h) as rules.py packs them.
 * test/unit/core/test_compiled.py holds it to the numpy code. */
#include "kpy.h"
#include "fci_move.h"

static inline npy_bool *k_bvec(PyObject *o, npy_intp size, const char *name)
{
    if (!PyArray_Check(o) || PyArray_TYPE((PyArrayObject *)o) != NPY_BOOL
        || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)o) || PyArray_SIZE((PyArrayObject *)o) != size
        || !PyArray_ISWRITEABLE((PyArrayObject *)o)) {
        PyErr_Format(PyExc_TypeError, "%s must be a writable C-contiguous bool array of %zd values", name,
                     (Py_ssize_t)size);
        return NULL;
    }
    return (npy_bool *)PyArray_DATA((PyArrayObject *)o);
}

/* a read-only float64 vector of `size` values, any alignment (p NULL: not one) */
static inline kin in_vec(PyObject *o, npy_intp size)
{
    kin none = {NULL};
    return k_size1(o) == size ? k_data(o) : none;
}

static PyObject *move(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 12, "move"))
        return NULL;
    fci_move_io io;
    io.tau_ext_hat.p = NULL, io.wrench_ext_hat.p = NULL;
    double Kbuf[64];
    io.tau_sent = k_out(a[5], FCI_NJ, "tau_sent"), io.tau_d = k_out(a[6], FCI_NJ, "tau_d");
    io.contact = k_bvec(a[7], FCI_NJ, "contact"), io.c_contact = k_bvec(a[8], 6, "c_contact");
    const double *K = k_consts(a[9], fci_consts_size(0), "K", Kbuf, 64);
    io.reflex = PyObject_IsTrue(a[10]), io.rate_limiter = PyObject_IsTrue(a[11]);
    if (!io.tau_sent || !io.tau_d || !io.contact || !io.c_contact || !K || io.reflex < 0 || io.rate_limiter < 0)
        return NULL;
    io.command = in_vec(a[0], FCI_NJ), io.q = in_vec(a[1], FCI_NJ), io.dq = in_vec(a[2], FCI_NJ);
    if (!io.command.p || !io.q.p || !io.dq.p)
        return PyLong_FromLong(-1);
    if (a[3] != Py_None && !(io.tau_ext_hat = in_vec(a[3], FCI_NJ)).p)
        return PyLong_FromLong(-1);
    if (a[4] != Py_None && !(io.wrench_ext_hat = in_vec(a[4], 6)).p)
        return PyLong_FromLong(-1);
    for (int i = 0; i < FCI_NJ; i++)
        if (!isfinite(KI(io.command, i)))
            return PyLong_FromLong(-1); /* command_not_finite: the numpy path raises it */
    fci_consts c;
    fci_consts_bind(&c, K, 0);
    return PyLong_FromLong(fci_move_core(&c, &io));
}

static const kc_table layouts[] = {KC_TABLE("fci", fci), {NULL, NULL, 0}};

static PyObject *layout(PyObject *self, PyObject *const *a, Py_ssize_t nargs) { return k_layout(layouts, a, nargs); }

static PyMethodDef methods[] = {
    {"move", (PyCFunction)(void (*)(void))move, METH_FASTCALL, "one running FCI cycle with a valid command"},
    {"_layout", (PyCFunction)(void (*)(void))layout, METH_FASTCALL,
     "_layout(kernel, n) -> ((name, offset, size), ...): a kernel's constants struct"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_fci_kernels", "FciRules' running cycle (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__fci_kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

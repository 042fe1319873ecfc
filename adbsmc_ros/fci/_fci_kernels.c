/* adbsmc_ros.fci._fci_kernels: FciRules.cycle's running cycle compiled (docs/speed.md, "The compiled path").
 *
 * move(command, q, dq, tau_ext_hat, wrench_ext_hat, tau_sent, tau_d, contact, c_contact, K, reflex,
 *      rate_limiter) is one cycle of a running loop (mode Move, no error, not the first command) with a
 * valid command, as FciRules.cycle's numpy code does it: contact flags, the state checks (limits,
 * speeds, reflexes), then the rate rule and the τ_max clamp. It returns
 *   -1  when the cycle is not that case (no command, a command that is not 7 finite float64 values,
 *       q / dq / the estimates not float64 vectors of 7 / 6 values): nothing written, the caller's
 *       numpy path runs the cycle;
 *   else a bit set: 1 joint_position_limits_violation, 2 joint_velocity_violation, 4 joint_reflex,
 *       8 cartesian_reflex (then nothing else is written), 16 controller_torque_discontinuity (rate
 *       rule without the limiter; nothing written), 32 rate-limited, 64 clamped (tau_sent, tau_d
 *       written).
 * K = [τ_max, q_min, q_max, q̇_max, reflex lower, reflex upper (7 each), cartesian lower, upper (6 each),
 *      τ̇_max·dt, its tolerance-widened limit]. test/test_compiled.py holds it to the numpy code. */
#include "_kernels_common.h"

#define NJ 7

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
    double *sent = k_out(a[5], NJ, "tau_sent"), *taud = k_out(a[6], NJ, "tau_d");
    npy_bool *ct = k_bvec(a[7], NJ, "contact"), *cc = k_bvec(a[8], 6, "c_contact");
    const kin K = k_in(a[9], 6 * NJ + 12 + 2, "K");
    int reflex = PyObject_IsTrue(a[10]), limiter = PyObject_IsTrue(a[11]);
    if (!sent || !taud || !ct || !cc || !K.p || reflex < 0 || limiter < 0)
        return NULL;
    const kin cmd = in_vec(a[0], NJ), q = in_vec(a[1], NJ), dq = in_vec(a[2], NJ);
    kin th = {NULL}, wh = {NULL};
    if (!cmd.p || !q.p || !dq.p)
        return PyLong_FromLong(-1);
    if (a[3] != Py_None && !(th = in_vec(a[3], NJ)).p)
        return PyLong_FromLong(-1);
    if (a[4] != Py_None && !(wh = in_vec(a[4], 6)).p)
        return PyLong_FromLong(-1);
    for (int i = 0; i < NJ; i++)
        if (!isfinite(KI(cmd, i)))
            return PyLong_FromLong(-1); /* command_not_finite: the numpy path raises it */
    const kin tmax = K, qmin = k_at(K, NJ), qmax = k_at(K, 2 * NJ), dqmax = k_at(K, 3 * NJ), lo = k_at(K, 4 * NJ),
              up = k_at(K, 5 * NJ), clo = k_at(K, 6 * NJ), cup = k_at(K, 6 * NJ + 6);
    const double dtau = KI(K, 6 * NJ + 12), limit = KI(K, 6 * NJ + 13);
    /* contact flags: above the lower thresholds; non-finite counts as contact */
    for (int i = 0; i < NJ; i++)
        ct[i] = th.p ? !(fabs(KI(th, i)) <= KI(lo, i)) : 0;
    for (int i = 0; i < 6; i++)
        cc[i] = wh.p ? !(fabs(KI(wh, i)) <= KI(clo, i)) : 0;
    /* state checks on the measured state (non-finite values are violations) */
    long code = 0;
    for (int i = 0; i < NJ; i++) {
        if (!(KI(q, i) >= KI(qmin, i) && KI(q, i) <= KI(qmax, i)))
            code |= 1;
        if (!(fabs(KI(dq, i)) <= KI(dqmax, i)))
            code |= 2;
        if (reflex && th.p && !(fabs(KI(th, i)) <= KI(up, i)))
            code |= 4;
    }
    if (reflex && wh.p)
        for (int i = 0; i < 6; i++)
            if (!(fabs(KI(wh, i)) <= KI(cup, i)))
                code |= 8;
    if (code)
        return PyLong_FromLong(code);
    /* the rate rule on the command as sent, then the τ_max clamp */
    double s[NJ];
    int over = 0;
    for (int i = 0; i < NJ; i++)
        if (fabs(KI(cmd, i) - sent[i]) > limit)
            over = 1;
    if (over && !limiter)
        return PyLong_FromLong(16);
    for (int i = 0; i < NJ; i++)
        s[i] = over ? sent[i] + k_clip(KI(cmd, i) - sent[i], -dtau, dtau) : KI(cmd, i);
    if (over)
        code |= 32;
    for (int i = 0; i < NJ; i++) {
        double t = k_clip(s[i], -KI(tmax, i), KI(tmax, i));
        if (t != s[i])
            code |= 64;
        sent[i] = s[i];
        taud[i] = t;
    }
    return PyLong_FromLong(code);
}

static PyMethodDef methods[] = {
    {"move", (PyCFunction)(void (*)(void))move, METH_FASTCALL, "one running FCI cycle with a valid command"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_fci_kernels", "FciRules' running cycle (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__fci_kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

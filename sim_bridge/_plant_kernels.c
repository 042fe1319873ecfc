/* sim_bridge._plant_kernels: the plants' per-cycle arithmetic compiled (docs/speed.md, "The compiled path").
 *
 * The bindings (argument parsing) of two pure C headers. PandaPlant (csrc/panda_plant.h; around MuJoCo's
 * mj_step1 / mj_step2, which stay MuJoCo's): begin (the torque checks and
 * sums of a period), substep (the contact torque of the step before, Gaz friction from q̇ into
 * qfrc_applied), after (divergence, q̈, τ_J, the truth's mean, the nominal model's state), estimate
 * (τ̂_ext's raw value and low-pass), wrench (F̂ = (J Jᵀ + εI)⁻¹ J τ̂ by Cholesky), absmax (the input
 * checks' max |τ|). TwoDofPlant: rk4 (one control period of RK4 sub-steps on the paper's 2-DOF arm, the
 * state disturbance w(q, q̇) of the paper's Case One with the campaign's joint friction; its arithmetic in
 * csrc/twolink_rk4.h, the arm's in adbsmc_ros/core/csrc/twolink.h).
 * Each is the numpy / scalar Python code of its class (the reference) in the same order of operations;
 * test/unit/core/test_compiled.py holds them to it. Built with -ffp-contract=off. */
#include "kpy.h"
#include "panda_plant.h"
#include "twolink_rk4.h"

#define NJ PANDA_NJ

/* a read-only float64 vector of `size` values, any alignment (p NULL: not one) */
static inline kin in_vec(PyObject *o, npy_intp size)
{
    kin none = {NULL};
    return k_size1(o) == size ? k_data(o) : none;
}

/* begin(tau, tau_ext or None, base, truth_sum, n_substeps, qvel, dq_start, fric_sum) -> panda_begin's 1 or 0,
 * -1 when τ or τ_ext is not 7 float64 values (nothing written) */
static PyObject *begin(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 8, "begin"))
        return NULL;
    long nsub;
    const panda_sums s = {k_out(a[2], NJ, "base"), k_out(a[3], NJ, "truth_sum"), k_out(a[6], NJ, "dq_start"),
                          k_out(a[7], NJ, "fric_sum")};
    const kin qvel = k_in(a[5], NJ, "qvel");
    if (!s.base || !s.truth_sum || !qvel.p || !s.dq_start || !s.fric_sum || k_long(a[4], &nsub))
        return NULL;
    const kin tau = in_vec(a[0], NJ);
    kin te = {NULL};
    if (!tau.p || (a[1] != Py_None && !(te = in_vec(a[1], NJ)).p))
        return PyLong_FromLong(-1);
    return PyLong_FromLong(panda_begin(tau, te, nsub, qvel, &s));
}

/* substep(qvel, base, qfrc_applied, F, tau_f, fric_sum, friction, qfrc_constraint or None, truth_sum):
 * panda_substep; F = GAZ_CONSTS (csrc/panda_plant.h) */
static PyObject *substep(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 9, "substep"))
        return NULL;
    double Fbuf[4 * NJ];
    const kin qvel = k_in(a[0], NJ, "qvel"), base = k_in(a[1], NJ, "base");
    const double *Fv = k_consts(a[3], gaz_consts_size(0), "F", Fbuf, 4 * NJ);
    double *qa = k_out(a[2], NJ, "qfrc_applied"), *tf = k_out(a[4], NJ, "tau_f");
    const panda_sums s = {NULL, k_out(a[8], NJ, "truth_sum"), NULL, k_out(a[5], NJ, "fric_sum")};
    kin qc = {NULL};
    int friction = PyObject_IsTrue(a[6]);
    if (!qvel.p || !base.p || !qa || !Fv || !tf || !s.fric_sum || !s.truth_sum || friction < 0)
        return NULL;
    if (a[7] != Py_None && !(qc = k_in(a[7], NJ, "qfrc_constraint")).p)
        return NULL;
    gaz_consts F;
    gaz_consts_bind(&F, Fv, 0);
    panda_substep(&F, friction, qvel, base, qc, qa, tf, &s);
    Py_RETURN_NONE;
}

/* after(qpos, qvel, dq_start, ddq, tau, fric_sum, B, tau_J, truth_sum, truth, inv_n, control_dt, max_speed,
 * qfrc_constraint, nqpos, nqvel, nqacc) -> panda_after's result as a bool */
static PyObject *after(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 17, "after"))
        return NULL;
    panda_after_io io = {k_in(a[0], NJ, "qpos"), k_in(a[1], NJ, "qvel"), k_in(a[2], NJ, "dq_start"),
                         k_in(a[4], NJ, "tau"), k_in(a[5], NJ, "fric_sum"), k_in(a[6], NJ, "B"),
                         k_in(a[13], NJ, "qfrc_constraint"), 0.0, 0.0, 0.0,
                         k_out(a[3], NJ, "ddq"), k_out(a[7], NJ, "tau_J"), k_out(a[8], NJ, "truth_sum"),
                         k_out(a[9], NJ, "truth"), k_out(a[14], NJ, "nqpos"), k_out(a[15], NJ, "nqvel"),
                         k_out(a[16], NJ, "nqacc")};
    if (!io.qpos.p || !io.qvel.p || !io.dq_start.p || !io.ddq || !io.tau.p || !io.fric_sum.p || !io.armature.p
        || !io.tau_J || !io.truth_sum || !io.truth || !io.qfrc_constraint.p || !io.nqpos || !io.nqvel || !io.nqacc
        || k_double(a[10], &io.inv_n) || k_double(a[11], &io.control_dt) || k_double(a[12], &io.max_speed))
        return NULL;
    return PyBool_FromLong(panda_after(&io));
}

/* estimate(model_torque, tau_J, raw, hat, alpha): panda_estimate */
static PyObject *estimate(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "estimate"))
        return NULL;
    double alpha;
    const kin m = k_in(a[0], NJ, "model_torque"), tJ = k_in(a[1], NJ, "tau_J");
    double *raw = k_out(a[2], NJ, "raw"), *hat = k_out(a[3], NJ, "hat");
    if (!m.p || !tJ.p || !raw || !hat || k_double(a[4], &alpha))
        return NULL;
    panda_estimate(m, tJ, alpha, raw, hat);
    Py_RETURN_NONE;
}

/* wrench(jac (6, 7), tau (7), out (6)) -> panda_wrench's result as a bool (PandaPlant.wrench_ext_hat's numpy
 * code uses LU: same to round-off) */
static PyObject *wrench(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "wrench"))
        return NULL;
    const kin J = k_in(a[0], 6 * NJ, "jac"), tau = k_in(a[1], NJ, "tau");
    double *out = k_out(a[2], 6, "out");
    if (!J.p || !tau.p || !out)
        return NULL;
    return PyBool_FromLong(panda_wrench(J, tau, out));
}

/* absmax(a) -> max |a_i| of a float64 vector as np.abs(a).max() (NaN when a value is NaN; 0.0 when empty) */
static PyObject *absmax(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 1, "absmax"))
        return NULL;
    npy_intp n = k_size(a[0]);
    if (n < 0)
        return PyErr_Format(PyExc_TypeError, "absmax: a must be a C-contiguous float64 array");
    return PyFloat_FromDouble(panda_absmax(k_data(a[0]), n));
}

/* -- the 2-DOF plant ------------------------------------------------------------------------------ */

/* rk4(q, dq, tau, P, W, h, n_substeps, max_speed, q_out, dq_out) -> 1, 0 when |q̇| left max_speed
 * (or became NaN) in a sub-step, -1 when τ is not finite (nothing written); P = TWOLINK_PLANT_CONSTS,
 * W = PAPER_W_CONSTS (csrc/twolink_rk4.h); TwoDofPlant._rk4_fast's arithmetic */
static PyObject *rk4(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 10, "rk4"))
        return NULL;
    double Pbuf[16], Wbuf[16];
    twolink_rk4_steps steps;
    const kin q = k_in(a[0], 2, "q"), dq = k_in(a[1], 2, "dq"), tau = k_in(a[2], 2, "tau");
    const double *Pv = k_consts(a[3], twolink_plant_consts_size(0), "P", Pbuf, 16);
    const double *Wv = k_consts(a[4], paper_w_consts_size(0), "W", Wbuf, 16);
    double *qo = k_out(a[8], 2, "q_out"), *dqo = k_out(a[9], 2, "dq_out");
    if (!q.p || !dq.p || !tau.p || !Pv || !Wv || !qo || !dqo || k_double(a[5], &steps.h)
        || k_long(a[6], &steps.n_substeps) || k_double(a[7], &steps.vmax))
        return NULL;
    const twolink_plant P = twolink_plant_of(Pv, Wv);
    const double t1 = KI(tau, 0), t2 = KI(tau, 1);
    if (!isfinite(t1) || !isfinite(t2))
        return PyLong_FromLong(-1);
    double q0[2] = {KI(q, 0), KI(q, 1)}, dq0[2] = {KI(dq, 0), KI(dq, 1)};
    const twolink_rk4_io io = {q0, dq0, qo, dqo};
    return PyLong_FromLong(twolink_rk4(&P, &io, &steps, t1, t2));
}

static const kc_table layouts[] = {
    KC_TABLE("gaz", gaz), KC_TABLE("twolink_plant", twolink_plant), KC_TABLE("paper_w", paper_w), {NULL, NULL, 0},
};

static PyObject *layout(PyObject *self, PyObject *const *a, Py_ssize_t nargs) { return k_layout(layouts, a, nargs); }

static PyMethodDef methods[] = {
    {"begin", (PyCFunction)(void (*)(void))begin, METH_FASTCALL, "PandaPlant.step: the period's torque"},
    {"substep", (PyCFunction)(void (*)(void))substep, METH_FASTCALL, "PandaPlant.step: friction into qfrc_applied"},
    {"after", (PyCFunction)(void (*)(void))after, METH_FASTCALL, "PandaPlant.step: divergence, q̈, τ_J, truth"},
    {"estimate", (PyCFunction)(void (*)(void))estimate, METH_FASTCALL, "PandaPlant: τ̂_ext raw and filtered"},
    {"wrench", (PyCFunction)(void (*)(void))wrench, METH_FASTCALL, "PandaPlant.wrench_ext_hat's solve"},
    {"rk4", (PyCFunction)(void (*)(void))rk4, METH_FASTCALL, "TwoDofPlant: one control period of RK4"},
    {"absmax", (PyCFunction)(void (*)(void))absmax, METH_FASTCALL, "max |a|, NaN-propagating (input checks)"},
    {"_layout", (PyCFunction)(void (*)(void))layout, METH_FASTCALL,
     "_layout(kernel, n) -> ((name, offset, size), ...): a kernel's constants struct"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_plant_kernels", "the plants' compiled kernels (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__plant_kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

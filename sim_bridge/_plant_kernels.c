/* sim_bridge._plant_kernels: the plants' per-cycle arithmetic compiled (docs/speed.md, "The compiled path").
 *
 * PandaPlant (around MuJoCo's mj_step1 / mj_step2, which stay MuJoCo's): begin (the torque checks and
 * sums of a period), substep (the contact torque of the step before, Gaz friction from q̇ into
 * qfrc_applied), after (divergence, q̈, τ_J, the truth's mean, the nominal model's state), estimate
 * (τ̂_ext's raw value and low-pass), wrench (F̂ = (J Jᵀ + εI)⁻¹ J τ̂ by Cholesky), absmax (the input
 * checks' max |τ|). TwoDofPlant: rk4 (one control period of RK4 sub-steps on the paper's 2-DOF arm, the
 * state disturbance w(q, q̇) of the paper's Case One with the campaign's joint friction; its arithmetic in
 * csrc/twolink_rk4.h, the arm's in adbsmc_ros/core/csrc/twolink.h).
 * Each is the numpy / scalar Python code of its class (the reference) in the same order of operations;
 * test/test_compiled.py holds them to it. Built with -ffp-contract=off. */
#include "kpy.h"
#include "twolink_rk4.h"

#define NJ 7

/* a read-only float64 vector of `size` values, any alignment (p NULL: not one) */
static inline kin in_vec(PyObject *o, npy_intp size)
{
    kin none = {NULL};
    return k_size1(o) == size ? k_data(o) : none;
}

/* begin(tau, tau_ext or None, base, truth_sum, n_substeps, qvel, dq_start, fric_sum) -> 1 (base = τ
 * (+ τ_ext), truth_sum = τ_ext · n or 0, dq_start = q̇, fric_sum = 0), 0 when τ or τ_ext is 7 float64
 * values not all finite, -1 when either is not 7 float64 values (nothing written either way) */
static PyObject *begin(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 8, "begin"))
        return NULL;
    long nsub;
    double *base = k_out(a[2], NJ, "base"), *ts = k_out(a[3], NJ, "truth_sum");
    const kin qvel = k_in(a[5], NJ, "qvel");
    double *dq0 = k_out(a[6], NJ, "dq_start"), *fs = k_out(a[7], NJ, "fric_sum");
    if (!base || !ts || !qvel.p || !dq0 || !fs || k_long(a[4], &nsub))
        return NULL;
    const kin tau = in_vec(a[0], NJ);
    kin te = {NULL};
    if (!tau.p || (a[1] != Py_None && !(te = in_vec(a[1], NJ)).p))
        return PyLong_FromLong(-1);
    for (int i = 0; i < NJ; i++)
        if (!isfinite(KI(tau, i)) || (te.p && !isfinite(KI(te, i))))
            return PyLong_FromLong(0);
    for (int i = 0; i < NJ; i++) {
        base[i] = te.p ? KI(tau, i) + KI(te, i) : KI(tau, i);
        ts[i] = te.p ? KI(te, i) * (double)nsub : 0.0;
        dq0[i] = KI(qvel, i);
        fs[i] = 0.0;
    }
    return PyLong_FromLong(1);
}

/* substep(qvel, base, qfrc_applied, F, tau_f, fric_sum, friction, qfrc_constraint or None, truth_sum):
 * truth_sum += qfrc_constraint (the previous physics step's, when given), then qfrc_applied = base − τ_f(q̇)
 * with τ_f = φ1/2 tanh(φ2/2 (q̇ + φ3)) − offset, fric_sum += τ_f; F = [φ2/2, φ3, φ1/2, offset] (7 each) */
static PyObject *substep(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 9, "substep"))
        return NULL;
    const kin qvel = k_in(a[0], NJ, "qvel"), base = k_in(a[1], NJ, "base"), F = k_in(a[3], 4 * NJ, "F");
    double *qa = k_out(a[2], NJ, "qfrc_applied");
    double *tf = k_out(a[4], NJ, "tau_f"), *fs = k_out(a[5], NJ, "fric_sum");
    double *ts = k_out(a[8], NJ, "truth_sum");
    kin qc = {NULL};
    int friction = PyObject_IsTrue(a[6]);
    if (!qvel.p || !base.p || !qa || !F.p || !tf || !fs || !ts || friction < 0)
        return NULL;
    if (a[7] != Py_None && !(qc = k_in(a[7], NJ, "qfrc_constraint")).p)
        return NULL;
    if (qc.p)
        for (int i = 0; i < NJ; i++)
            ts[i] = ts[i] + KI(qc, i);
    for (int i = 0; i < NJ; i++) {
        if (friction) {
            double t = tanh(KI(F, i) * (KI(qvel, i) + KI(F, NJ + i)));
            t = t * KI(F, 2 * NJ + i);
            t = t - KI(F, 3 * NJ + i);
            tf[i] = t;
            qa[i] = KI(base, i) - t;
            fs[i] = fs[i] + t;
        } else {
            qa[i] = KI(base, i);
        }
    }
    Py_RETURN_NONE;
}

/* after(qpos, qvel, dq_start, ddq, tau, fric_sum, B, tau_J, truth_sum, truth, inv_n, control_dt, max_speed,
 * qfrc_constraint, nqpos, nqvel, nqacc) -> False when q or q̇ is not finite or |q̇| > max_speed (nothing
 * else written), else True with truth_sum += qfrc_constraint (the period's last physics step),
 * q̈ = (q̇ − q̇_start)/dt, τ_J = τ − fric_sum/n − B q̈, truth = truth_sum / n, and the nominal model's
 * state set for its gravity: nqpos = q, nqvel = 0, nqacc = q̈ (mj_rne without acceleration ignores it) */
static PyObject *after(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 17, "after"))
        return NULL;
    double inv_n, dt, vmax;
    const kin qpos = k_in(a[0], NJ, "qpos"), qvel = k_in(a[1], NJ, "qvel"), dq0 = k_in(a[2], NJ, "dq_start");
    const kin tau = k_in(a[4], NJ, "tau"), fs = k_in(a[5], NJ, "fric_sum"), B = k_in(a[6], NJ, "B");
    const kin qc = k_in(a[13], NJ, "qfrc_constraint");
    double *ddq = k_out(a[3], NJ, "ddq"), *tJ = k_out(a[7], NJ, "tau_J"), *ts = k_out(a[8], NJ, "truth_sum");
    double *tr = k_out(a[9], NJ, "truth");
    double *nq = k_out(a[14], NJ, "nqpos"), *nv = k_out(a[15], NJ, "nqvel"), *na = k_out(a[16], NJ, "nqacc");
    if (!qpos.p || !qvel.p || !dq0.p || !ddq || !tau.p || !fs.p || !B.p || !tJ || !ts || !tr || !qc.p || !nq || !nv
        || !na || k_double(a[10], &inv_n) || k_double(a[11], &dt) || k_double(a[12], &vmax))
        return NULL;
    for (int i = 0; i < NJ; i++)
        if (!isfinite(KI(qpos, i)) || !isfinite(KI(qvel, i)) || fabs(KI(qvel, i)) > vmax)
            Py_RETURN_FALSE;
    for (int i = 0; i < NJ; i++) {
        double d = (KI(qvel, i) - KI(dq0, i)) / dt;
        ddq[i] = d;
        tJ[i] = (KI(tau, i) - KI(fs, i) * inv_n) - KI(B, i) * d;
        ts[i] = ts[i] + KI(qc, i);
        tr[i] = ts[i] * inv_n;
        nq[i] = KI(qpos, i);
        nv[i] = 0.0;
        na[i] = d;
    }
    Py_RETURN_TRUE;
}

/* estimate(model_torque, tau_J, raw, hat, alpha): raw = model_torque − τ_J, hat += α (raw − hat) */
static PyObject *estimate(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 5, "estimate"))
        return NULL;
    double alpha;
    const kin m = k_in(a[0], NJ, "model_torque"), tJ = k_in(a[1], NJ, "tau_J");
    double *raw = k_out(a[2], NJ, "raw"), *hat = k_out(a[3], NJ, "hat");
    if (!m.p || !tJ.p || !raw || !hat || k_double(a[4], &alpha))
        return NULL;
    for (int i = 0; i < NJ; i++) {
        raw[i] = KI(m, i) - KI(tJ, i);
        hat[i] = hat[i] + alpha * (raw[i] - hat[i]);
    }
    Py_RETURN_NONE;
}

/* wrench(jac (6, 7), tau (7), out (6)) -> False if J Jᵀ + εI is not positive definite: F̂ = (J Jᵀ + εI)⁻¹ J τ,
 * ε = 1e-12 trace(J Jᵀ)/6, by Cholesky (PandaPlant.wrench_ext_hat's numpy code uses LU: same to round-off) */
static PyObject *wrench(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 3, "wrench"))
        return NULL;
    const kin J = k_in(a[0], 6 * NJ, "jac"), tau = k_in(a[1], NJ, "tau");
    double *out = k_out(a[2], 6, "out");
    if (!J.p || !tau.p || !out)
        return NULL;
    double A[36], b[6], L[36];
    double tr = 0.0;
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 6; j++) {
            double acc = 0.0;
            for (int k = 0; k < NJ; k++)
                acc += KI(J, i * NJ + k) * KI(J, j * NJ + k);
            A[i * 6 + j] = acc;
        }
        tr += A[i * 6 + i];
        double acc = 0.0;
        for (int k = 0; k < NJ; k++)
            acc += KI(J, i * NJ + k) * KI(tau, k);
        b[i] = acc;
    }
    const double eps = 1e-12 * tr / 6.0;
    for (int i = 0; i < 6; i++)
        A[i * 6 + i] += eps;
    for (int j = 0; j < 6; j++) {
        double d = A[j * 6 + j];
        for (int k = 0; k < j; k++)
            d -= L[j * 6 + k] * L[j * 6 + k];
        if (!(d > 0.0))
            Py_RETURN_FALSE;
        d = sqrt(d);
        L[j * 6 + j] = d;
        for (int i = j + 1; i < 6; i++) {
            double v = A[i * 6 + j];
            for (int k = 0; k < j; k++)
                v -= L[i * 6 + k] * L[j * 6 + k];
            L[i * 6 + j] = v / d;
        }
    }
    for (int i = 0; i < 6; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++)
            v -= L[i * 6 + k] * b[k];
        b[i] = v / L[i * 6 + i];
    }
    for (int i = 5; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < 6; k++)
            v -= L[k * 6 + i] * b[k];
        b[i] = v / L[i * 6 + i];
    }
    for (int i = 0; i < 6; i++)
        out[i] = b[i];
    Py_RETURN_TRUE;
}

/* absmax(a) -> max |a_i| of a float64 vector as np.abs(a).max() (NaN when a value is NaN; 0.0 when empty) */
static PyObject *absmax(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 1, "absmax"))
        return NULL;
    npy_intp n = k_size(a[0]);
    if (n < 0)
        return PyErr_Format(PyExc_TypeError, "absmax: a must be a C-contiguous float64 array");
    const kin x = k_data(a[0]);
    double m = 0.0;
    for (npy_intp i = 0; i < n; i++) {
        double v = fabs(KI(x, i));
        if (isnan(v))
            return PyFloat_FromDouble(v);
        if (v > m)
            m = v;
    }
    return PyFloat_FromDouble(m);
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
    KC_TABLE("twolink_plant", twolink_plant), KC_TABLE("paper_w", paper_w), {NULL, NULL, 0},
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

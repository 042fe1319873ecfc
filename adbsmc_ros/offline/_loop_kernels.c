/* adbsmc_ros.offline._loop_kernels: the offline 2-DOF closed loop of ADBSMC in one call (docs/speed.md,
 * "The offline loops in C").
 *
 * twolink_adbsmc runs cycles k0..k1 of run_case's loop — the controller's input block (load5), the nominal
 * TwoLinkModel.dynamics, ADBSMC's law with its observer, the recording of q, q̇, τ and the diagnostics, the
 * held disturbance added and TwoDofPlant's RK4 period with the Case One w(q, q̇) — through the very C the
 * per-call kernels run (law_adbsmc.h, twolink.h, twolink_rk4.h), in the same order: the same numbers bit
 * for bit as the loop of Python calls (test/unit/sim/test_two_dof_plant.py). Anything abnormal stops the loop with a
 * code; the caller then reruns the case on its reference path, which raises the error the user sees.
 * loop_run is the loop (pure C); twolink_adbsmc only parses its arguments. Built with -ffp-contract=off. */
#include "kpy.h"
#include "law_adbsmc.h"
#include "twolink.h"
#include "twolink_rk4.h"

/* the run's tables (N rows each): dt of each step (0 at k = 0), e^(−ε dt) (3), the reference q_d, q̇_d, q̈_d
 * and the held disturbance (2 each) */
typedef struct {
    const double *dts, *decay, *q_d, *dq_d, *ddq_d, *xi_held;
} loop_tables;

/* what the loop runs: the nominal arm (TwoLinkModel.kernel_terms), ADBSMC (its constants, observer mode
 * 0 / 1, rag), the plant and its RK4 period */
typedef struct {
    twolink_consts arm;
    adbsmc_consts law;
    long obs_mode;
    int rag;
    twolink_plant plant;
    twolink_rk4_steps steps;
} loop_setup;

/* the loop's state [q, q̇, K̂, z, ξ̂, τ_last] (13, read and updated) and the recording (rows k0..k−1): q, q̇,
 * τ (2 each) and the diagnostics [s, ĥ, K̂, ξ̂] (8) */
typedef struct {
    double *S, *q, *dq, *tau, *diag;
} loop_record;

/* cycles k0..k1; *k_end the cycle that did not finish (or k1); returns 0, or 1 an input not finite, 2 the
 * torque not finite, 3 the plant's torque not finite, 4 the plant diverged, 5 dt < 0 */
static long loop_run(const loop_setup *L, const loop_tables *T, const loop_record *R, long k0, long k1, long *k_end)
{
    double *S = R->S;
    double *q = S, *dq = S + 2, *tl = S + 11;
    double X[10], e_de_s[6], work[12], Mv[4], nle[2], G[2], tau[2], out[2], qn[2], dqn[2];
    const adbsmc_state st = {e_de_s, work, S + 4, S + 7, S + 9};
    const law_io io = {2, k_of(X), k_of(e_de_s), {(const char *)Mv, 2 * sizeof(double), sizeof(double)}, k_of(nle),
                       k_of(G), L->rag, tau, out, tl};
    long k = k0, code = 0;
    for (; k < k1; k++) {
        /* Controller.step's input block (load5): X = [q, q̇, q_d, q̇_d, q̈_d], [e, ė] */
        const double in[5][2] = {{q[0], q[1]}, {dq[0], dq[1]}, {T->q_d[2 * k], T->q_d[2 * k + 1]},
                                 {T->dq_d[2 * k], T->dq_d[2 * k + 1]}, {T->ddq_d[2 * k], T->ddq_d[2 * k + 1]}};
        int finite = 1;
        for (int i = 0; i < 2; i++) {
            for (int j = 0; j < 5; j++) {
                X[j * 2 + i] = in[j][i];
                if (!isfinite(in[j][i]))
                    finite = 0;
            }
            e_de_s[i] = in[0][i] - in[2][i];
            e_de_s[2 + i] = in[1][i] - in[3][i];
        }
        if (!finite) {
            code = 1;
            break;
        }
        adbsmc_step sp = {T->dts[k], L->obs_mode, {0.0, 0.0, 0.0}, k_of(tl)};
        if (sp.dt < 0.0) {
            code = 5;
            break;
        }
        twolink_dynamics(&L->arm, q, dq, Mv, nle, G);
        if (sp.dt > 0.0)
            sp.decay[0] = T->decay[3 * k], sp.decay[1] = T->decay[3 * k + 1], sp.decay[2] = T->decay[3 * k + 2];
        double h_hat;
        if (!adbsmc_core(&L->law, &io, &st, &sp, &h_hat)) {
            code = 2;
            break;
        }
        /* the recording: q, q̇ (the state the step read), τ, and the diagnostics [s, ĥ, K̂, ξ̂] */
        R->q[2 * k] = q[0], R->q[2 * k + 1] = q[1];
        R->dq[2 * k] = dq[0], R->dq[2 * k + 1] = dq[1];
        R->tau[2 * k] = out[0], R->tau[2 * k + 1] = out[1];
        const double *K = st.K_hat, *xi = st.xi;
        double *dg = R->diag + 8 * k;
        dg[0] = e_de_s[4], dg[1] = e_de_s[5], dg[2] = h_hat, dg[3] = K[0], dg[4] = K[1], dg[5] = K[2], dg[6] = xi[0],
        dg[7] = xi[1];
        /* the plant: τ + the held disturbance, one RK4 period */
        const double t1 = out[0] + T->xi_held[2 * k], t2 = out[1] + T->xi_held[2 * k + 1];
        if (!isfinite(t1) || !isfinite(t2)) {
            code = 3;
            break;
        }
        const twolink_rk4_io pio = {q, dq, qn, dqn};
        if (!twolink_rk4(&L->plant, &pio, &L->steps, t1, t2)) {
            code = 4;
            break;
        }
        q[0] = qn[0], q[1] = qn[1], dq[0] = dqn[0], dq[1] = dqn[1];
    }
    *k_end = k;
    return code;
}

/* every array of this kernel is one of the runner's own preallocated buffers: float64, C-contiguous,
 * aligned (read as plain double pointers; unlike the per-call kernels no received message reaches it),
 * exactly `size` values, writable when `w` (a TypeError naming the argument otherwise) */
static inline double *k_vec(PyObject *o, npy_intp size, int w, const char *name)
{
    if (!PyArray_Check(o) || !k_f64((PyArrayObject *)o) || !PyArray_ISALIGNED((PyArrayObject *)o)
        || PyArray_SIZE((PyArrayObject *)o) != size || (w && !PyArray_ISWRITEABLE((PyArrayObject *)o))) {
        PyErr_Format(PyExc_TypeError, "%s must be a %saligned C-contiguous float64 array of %zd values", name,
                     w ? "writable, " : "", (Py_ssize_t)size);
        return NULL;
    }
    return (double *)PyArray_DATA((PyArrayObject *)o);
}

/* twolink_adbsmc(k0, k1, dts, dec, qd, dqd, ddqd, xih, Pdyn, C, P, W, S, rq, rdq, rtau, diag, h, nsub, vmax,
 *                mode, rag) -> (k, code)
 * N = dts' size; dts (N,) the step's dt (0 at k = 0), dec (N, 3) e^(−ε dt), qd, dqd, ddqd, xih (N, 2) the
 * reference and the held disturbance; Pdyn (8) TwoLinkModel.kernel_terms (TWOLINK_CONSTS), C (29) ADBSMC's
 * constants (ADBSMC_CONSTS), P (9) / W (6) the plant's (TWOLINK_PLANT_CONSTS, PAPER_W_CONSTS); S (13) the loop's state [q, q̇, K̂, z, ξ̂, τ_last] (read
 * and updated); rq, rdq, rtau (N, 2) and diag (N, 8) = [s, ĥ, K̂, ξ̂] written at rows k0..k-1.
 * code 0: cycles k0..k1 ran (k = k1); else cycle k did not finish: 1 an input not finite, 2 the torque not
 * finite, 3 the plant's torque not finite, 4 the plant diverged, 5 dt < 0. */
static PyObject *twolink_adbsmc(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 22, "twolink_adbsmc"))
        return NULL;
    long k0, k1;
    loop_setup L;
    npy_intp N = k_size(a[2]);
    if (N < 0)
        return PyErr_Format(PyExc_TypeError, "twolink_adbsmc: dts must be a C-contiguous float64 array");
    const loop_tables T = {k_vec(a[2], N, 0, "dts"),   k_vec(a[3], 3 * N, 0, "dec"),   k_vec(a[4], 2 * N, 0, "qd"),
                           k_vec(a[5], 2 * N, 0, "dqd"), k_vec(a[6], 2 * N, 0, "ddqd"), k_vec(a[7], 2 * N, 0, "xih")};
    double *Pdyn = k_vec(a[8], twolink_consts_size(0), 0, "Pdyn"), *C = k_vec(a[9], adbsmc_consts_size(2), 0, "C");
    double *Pv = k_vec(a[10], twolink_plant_consts_size(0), 0, "P"), *Wv = k_vec(a[11], paper_w_consts_size(0), 0, "W");
    const loop_record R = {k_vec(a[12], 13, 1, "S"), k_vec(a[13], 2 * N, 1, "rq"), k_vec(a[14], 2 * N, 1, "rdq"),
                           k_vec(a[15], 2 * N, 1, "rtau"), k_vec(a[16], 8 * N, 1, "diag")};
    if (!T.dts || !T.decay || !T.q_d || !T.dq_d || !T.ddq_d || !T.xi_held || !Pdyn || !C || !Pv || !Wv || !R.S || !R.q
        || !R.dq || !R.tau || !R.diag || k_long(a[0], &k0) || k_long(a[1], &k1) || k_double(a[17], &L.steps.h)
        || k_long(a[18], &L.steps.n_substeps) || k_double(a[19], &L.steps.vmax) || k_long(a[20], &L.obs_mode))
        return NULL;
    L.rag = PyObject_IsTrue(a[21]);
    if (L.rag < 0)
        return NULL;
    if (k0 < 0 || k1 < k0 || k1 > N)
        return PyErr_Format(PyExc_ValueError, "twolink_adbsmc: need 0 <= k0 <= k1 <= N = %zd", (Py_ssize_t)N);
    if (L.obs_mode != 0 && L.obs_mode != 1)
        return PyErr_Format(PyExc_ValueError, "twolink_adbsmc: mode must be 0 (no observer) or 1");
    twolink_consts_bind(&L.arm, Pdyn, 0);
    adbsmc_consts_bind(&L.law, C, 2);
    L.plant = twolink_plant_of(Pv, Wv);
    long k, code = loop_run(&L, &T, &R, k0, k1, &k);
    return Py_BuildValue("(ll)", k, code);
}

static PyMethodDef methods[] = {
    {"twolink_adbsmc", (PyCFunction)(void (*)(void))twolink_adbsmc, METH_FASTCALL,
     "the offline 2-DOF closed loop of ADBSMC, cycles k0..k1"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_loop_kernels", "the offline closed loops in C (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__loop_kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

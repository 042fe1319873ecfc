/* adbsmc_ros.experiments._loop_kernels: the offline 2-DOF closed loop of ADBSMC in one call (docs/speed.md,
 * "The offline loops in C").
 *
 * twolink_adbsmc runs cycles k0..k1 of run_case's loop — the controller's input block (load5), the nominal
 * TwoLinkModel.dynamics, ADBSMC's law with its observer, the recording of q, q̇, τ and the diagnostics, the
 * held disturbance added and TwoDofPlant's RK4 period with the Case One w(q, q̇) — through the very C the
 * per-call kernels run (_law_kernels.h, _twolink_rk4.h), in the same order: the same numbers bit for bit as
 * the loop of Python calls (test/test_two_dof_plant.py). Anything abnormal stops the loop with a code;
 * the caller then reruns the case on its reference path, which raises the error the user sees.
 * Built with -ffp-contract=off. */
#include "_kernels_common.h"
#include "_law_kernels.h"
#include "_twolink_rk4.h"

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
 * reference and the held disturbance; Pdyn (8) TwoLinkModel's dynamics terms, C (29) ADBSMC's kernel
 * constants, P (7) / W (6) the plant's rk4 terms; S (13) the loop's state [q, q̇, K̂, z, ξ̂, τ_last] (read
 * and updated); rq, rdq, rtau (N, 2) and diag (N, 8) = [s, ĥ, K̂, ξ̂] written at rows k0..k-1.
 * code 0: cycles k0..k1 ran (k = k1); else cycle k did not finish: 1 an input not finite, 2 the torque not
 * finite, 3 the plant's torque not finite, 4 the plant diverged, 5 dt < 0. */
static PyObject *twolink_adbsmc(PyObject *self, PyObject *const *a, Py_ssize_t nargs)
{
    if (k_nargs(nargs, 22, "twolink_adbsmc"))
        return NULL;
    long k0, k1, nsub, mode;
    double h, vmax;
    npy_intp N = k_size(a[2]);
    if (N < 0)
        return PyErr_Format(PyExc_TypeError, "twolink_adbsmc: dts must be a C-contiguous float64 array");
    double *dts = k_vec(a[2], N, 0, "dts"), *dec = k_vec(a[3], 3 * N, 0, "dec");
    double *qd = k_vec(a[4], 2 * N, 0, "qd"), *dqd = k_vec(a[5], 2 * N, 0, "dqd");
    double *ddqd = k_vec(a[6], 2 * N, 0, "ddqd"), *xih = k_vec(a[7], 2 * N, 0, "xih");
    double *Pdyn = k_vec(a[8], 8, 0, "Pdyn"), *C = k_vec(a[9], 12 * 2 + 5, 0, "C");
    double *Pv = k_vec(a[10], 7, 0, "P"), *Wv = k_vec(a[11], 6, 0, "W"), *S = k_vec(a[12], 13, 1, "S");
    double *rq = k_vec(a[13], 2 * N, 1, "rq"), *rdq = k_vec(a[14], 2 * N, 1, "rdq");
    double *rtau = k_vec(a[15], 2 * N, 1, "rtau"), *diag = k_vec(a[16], 8 * N, 1, "diag");
    if (!dts || !dec || !qd || !dqd || !ddqd || !xih || !Pdyn || !C || !Pv || !Wv || !S || !rq || !rdq || !rtau
        || !diag || k_long(a[0], &k0) || k_long(a[1], &k1) || k_double(a[17], &h) || k_long(a[18], &nsub)
        || k_double(a[19], &vmax) || k_long(a[20], &mode))
        return NULL;
    int rag = PyObject_IsTrue(a[21]);
    if (rag < 0)
        return NULL;
    if (k0 < 0 || k1 < k0 || k1 > N)
        return PyErr_Format(PyExc_ValueError, "twolink_adbsmc: need 0 <= k0 <= k1 <= N = %zd", (Py_ssize_t)N);
    if (mode != 0 && mode != 1)
        return PyErr_Format(PyExc_ValueError, "twolink_adbsmc: mode must be 0 (no observer) or 1");
    const twolink P = {Pv[0], Pv[1], Pv[2], Pv[3], Pv[4], Pv[5], Pv[6], Wv[0] != 0.0, Wv[1] != 0.0,
                       Wv[2], Wv[3], Wv[4], Wv[5]};
    double *q = S, *dq = S + 2, *K = S + 4, *z = S + 7, *xi = S + 9, *tl = S + 11;
    double X[10], B[6], W6[12], Mv[4], nle[2], G[2], tau[2], out[2], qn[2], dqn[2];
    const kmat M = {(const char *)Mv, 2 * sizeof(double), sizeof(double)};
    long k = k0, code = 0;
    for (; k < k1; k++) {
        /* Controller.step's input block (load5): X = [q, q̇, q_d, q̇_d, q̈_d], [e, ė] */
        const double in[5][2] = {{q[0], q[1]}, {dq[0], dq[1]}, {qd[2 * k], qd[2 * k + 1]},
                                 {dqd[2 * k], dqd[2 * k + 1]}, {ddqd[2 * k], ddqd[2 * k + 1]}};
        int finite = 1;
        for (int i = 0; i < 2; i++) {
            for (int j = 0; j < 5; j++) {
                X[j * 2 + i] = in[j][i];
                if (!isfinite(in[j][i]))
                    finite = 0;
            }
            B[i] = in[0][i] - in[2][i];
            B[2 + i] = in[1][i] - in[3][i];
        }
        if (!finite) {
            code = 1;
            break;
        }
        const double dt = dts[k];
        if (dt < 0.0) {
            code = 5;
            break;
        }
        two_link_core(Pdyn, q, dq, Mv, nle, G);
        const double d0 = dt > 0.0 ? dec[3 * k] : 0.0, d1 = dt > 0.0 ? dec[3 * k + 1] : 0.0,
                     d2 = dt > 0.0 ? dec[3 * k + 2] : 0.0;
        double h_hat;
        if (!adbsmc_law_core(2, X, B, W6, M, nle, G, C, K, z, xi, tl, tau, out, tl, dt, mode, rag, d0, d1, d2,
                             &h_hat)) {
            code = 2;
            break;
        }
        /* the recording: q, q̇ (the state the step read), τ, and the diagnostics [s, ĥ, K̂, ξ̂] */
        rq[2 * k] = q[0], rq[2 * k + 1] = q[1];
        rdq[2 * k] = dq[0], rdq[2 * k + 1] = dq[1];
        rtau[2 * k] = out[0], rtau[2 * k + 1] = out[1];
        double *dg = diag + 8 * k;
        dg[0] = B[4], dg[1] = B[5], dg[2] = h_hat, dg[3] = K[0], dg[4] = K[1], dg[5] = K[2], dg[6] = xi[0],
        dg[7] = xi[1];
        /* the plant: τ + the held disturbance, one RK4 period */
        const double t1 = out[0] + xih[2 * k], t2 = out[1] + xih[2 * k + 1];
        if (!isfinite(t1) || !isfinite(t2)) {
            code = 3;
            break;
        }
        if (!twolink_rk4(&P, q, dq, t1, t2, h, nsub, vmax, qn, dqn)) {
            code = 4;
            break;
        }
        q[0] = qn[0], q[1] = qn[1], dq[0] = dqn[0], dq[1] = dqn[1];
    }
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

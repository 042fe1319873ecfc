/* adbsmc_ros.core._kernels: the compiled control step (docs/speed.md, "The compiled path") — the module.
 *
 * Its functions live in csrc/: the laws' bindings (bind_laws.c) over one pure C header per law
 * (law_*.h, each with its constants struct), the models, references and disturbances (bind_signals.c,
 * the two-link arm from twolink.h) and the marshalling (bind_marshal.c). Each kernel is the numpy code
 * of its class (the reference: ADBSMC._law, SMC._law, ...) written as loops over the same preallocated
 * buffers, in the same order of operations; sums and matrix-vector products are plain left-to-right
 * loops, and the observer's (M + dt X^-1)^-1 (z - r) is a Cholesky solve. Built with -ffp-contract=off:
 * no fused multiply-add, IEEE as numpy. test/unit/core/test_compiled.py holds every kernel to its reference. */
#define K_MODULE_TU
#include "bindings.h"
#include "law_adbsmc.h"
#include "law_aismc.h"
#include "law_ctpd.h"
#include "law_impedance.h"
#include "law_smc.h"
#include "law_t2f.h"
#include "signals.h"
#include "twolink.h"

/* the constants structs' layouts, from the X-macro lists they are declared from (test/unit/core/test_kernel_layout.py) */
static const kc_table layouts[] = {
    KC_TABLE("adbsmc", adbsmc), KC_TABLE("smc", smc), KC_TABLE("aismc", aismc), KC_TABLE("t2f", t2f),
    KC_TABLE("impedance", impedance), KC_TABLE("ctpd", ctpd), KC_TABLE("two_link", twolink), KC_TABLE("sinusoid", sinusoid),
    {NULL, NULL, 0},
};

static PyObject *layout(PyObject *self, PyObject *const *a, Py_ssize_t nargs) { return k_layout(layouts, a, nargs); }

#define K_METHOD(name, doc) {#name, (PyCFunction)(void (*)(void))name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    K_METHOD(two_link, "TwoLinkModel.dynamics"),
    K_METHOD(sinusoid, "JointSinusoid's three arrays"),
    K_METHOD(load5, "the five inputs into the block, [e, ė]"),
    K_METHOD(applied, "set_applied_torque's update"),
    K_METHOD(adbsmc_law, "ADBSMC with its observer"),
    K_METHOD(smc_law, "SMC"),
    K_METHOD(aismc_law, "AISMC"),
    K_METHOD(t2f_law, "T2F-SFOSMC"),
    K_METHOD(impedance_law, "joint impedance"),
    K_METHOD(ctpd_law, "computed-torque PD"),
    K_METHOD(smooth_filter, "SmoothStart's running cycle"),
    K_METHOD(gather, "a state's q, dq by index, and their finiteness"),
    K_METHOD(pack, "ControlLoop's internals laid out"),
    K_METHOD(rows, "vectors into row k of arrays (recording)"),
    K_METHOD(put_diag, "InternalsRecorder's row k"),
    K_METHOD(ar1, "RandomTorque's recursion"),
    K_METHOD(paper_w, "PaperW at every row of q"),
    {"_layout", (PyCFunction)(void (*)(void))layout, METH_FASTCALL,
     "_layout(kernel, n) -> ((name, offset, size), ...): a kernel's constants struct for n joints"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_kernels", "compiled control-step kernels (docs/speed.md)",
                                    -1, methods};

PyMODINIT_FUNC PyInit__kernels(void)
{
    import_array();
    return PyModule_Create(&moddef);
}

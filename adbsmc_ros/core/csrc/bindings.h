/* The functions of adbsmc_ros.core._kernels, by binding file (their module table: _kernels.c). */
#ifndef ADBSMC_BINDINGS_H
#define ADBSMC_BINDINGS_H

#include "kpy.h"

#define K_FN(name) PyObject *name(PyObject *self, PyObject *const *a, Py_ssize_t nargs)

/* bind_laws.c: the controllers' step (input block, applied torque) and the six laws */
K_FN(load5);
K_FN(applied);
K_FN(adbsmc_law);
K_FN(smc_law);
K_FN(aismc_law);
K_FN(t2f_law);
K_FN(impedance_law);
K_FN(ctpd_law);

/* bind_signals.c: the models, references and disturbances */
K_FN(two_link);
K_FN(sinusoid);
K_FN(smooth_filter);
K_FN(ar1);
K_FN(paper_w);

/* bind_marshal.c: messages and diagnostics into and out of arrays (no law) */
K_FN(gather);
K_FN(pack);
K_FN(rows);
K_FN(put_diag);

#endif

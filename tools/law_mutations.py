#!/usr/bin/env python3
"""Hand-written mutants of the ADBSMC law, its observer and the FCI rules, on both paths (issues 9, 23).

Each mutant is one source edit (a few exact text replacements) of either

* the numpy reference (``adbsmc_ros/core/controllers/adbsmc.py``, ``.../base.py``, ``core/observer.py``,
  ``core/models.py``, ``fci/rules.py``), tested with ``ADBSMC_COMPILED=0`` (the numpy path), or
* the C kernels (``core/csrc/law_adbsmc.h``, ``core/csrc/law_common.h``, ``core/csrc/bind_laws.c``,
  ``fci/csrc/fci_move.h``, ``fci/_fci_kernels.c``), rebuilt for the mutant and tested with the compiled
  path on,

applied to a scratch copy of the sources (adbsmc_ros, sim_bridge, config, test, setup.py, pytest.ini) in a
temporary folder: the tree is never modified. The copy comes first on PYTHONPATH; the extensions are built
in it once (``setup.py build_ext --inplace``) and, for a C mutant, the extensions whose compile reads the
mutated file (setup.py's ext_modules: their sources and, transitively, the headers they ``#include "..."``,
found as the compiler finds them: the including file's folder, then the extension's include dirs) are
deleted and rebuilt (setuptools rebuilds the rest only when out of date; a mutant that does not compile is
an error, never a kill). A small pytest plugin records, at the end of each test session, which ``adbsmc_ros`` was
imported and which kernels were loaded from where: a numpy run must have loaded none, a compiled run the
freshly built kernels of the copy — else the run is an error.

Before any mutant, the unmutated copy must pass the tests on both paths. Every pattern must occur exactly
once in today's sources (test/unit/core/test_law_mutations_tool.py checks it too): a rewrite that removes one makes
this tool exit 2 instead of silently skipping a mutant.

    .venv/bin/python tools/law_mutations.py [--path numpy|c|both] [--only KEY ...] [--list] [--check]

Exit status: 0 every mutant killed, 1 a mutant survived, 2 a pattern, build, baseline or path check failed.
docs/testing.md §1 has the table and the survivors' explanations.
"""
from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# the sources of each path
ADBSMC, BASE = "adbsmc_ros/core/controllers/adbsmc.py", "adbsmc_ros/core/controllers/base.py"
OBS, MODELS, RULES = "adbsmc_ros/core/observer.py", "adbsmc_ros/core/models.py", "adbsmc_ros/fci/rules.py"
LAW_H, COMMON_H = "adbsmc_ros/core/csrc/law_adbsmc.h", "adbsmc_ros/core/csrc/law_common.h"
BIND_LAWS = "adbsmc_ros/core/csrc/bind_laws.c"
FCI_H, FCI_C = "adbsmc_ros/fci/csrc/fci_move.h", "adbsmc_ros/fci/_fci_kernels.c"

#: setup.py's ext_modules, read by running setup.py with setuptools.setup replaced (the module's name, its
#: sources and include dirs as setup.py gives them); printed as JSON by a child Python in the tree's root
_EXT_SCRIPT = """
import json, sys
import setuptools
got = {}
setuptools.setup = lambda **kw: got.update(kw)
sys.argv = ["setup.py"]
exec(compile(open("setup.py", encoding="utf-8").read(), "setup.py", "exec"), {"__name__": "__main__"})
print(json.dumps([{"name": e.name, "sources": list(e.sources), "include_dirs": list(e.include_dirs)}
                  for e in got.get("ext_modules") or []]))
"""
_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]+"([^"]+)"', re.M)


@functools.lru_cache(maxsize=None)
def extensions(root: str = REPO) -> dict:
    """setup.py's extension modules at ``root``: {module: (sources, include dirs)}. ToolError when setup.py
    cannot be read or lists none (no numpy at build time: no compiled path to mutate)."""
    res = subprocess.run([sys.executable, "-c", _EXT_SCRIPT], cwd=root, capture_output=True, text=True, timeout=300)
    if res.returncode:
        raise ToolError(f"cannot read setup.py's ext_modules:\n{res.stderr[-2000:]}")
    exts = {e["name"]: (tuple(e["sources"]), tuple(e["include_dirs"])) for e in json.loads(res.stdout.splitlines()[-1])}
    if not exts:
        raise ToolError("setup.py lists no extension module")
    return exts


def includes(root: str, sources, include_dirs) -> set[str]:
    """Every file of the tree at ``root`` that a compile of ``sources`` reads: the sources and, transitively,
    their ``#include "..."`` headers, looked up as the compiler does (the including file's folder, then
    ``include_dirs`` in order). Paths relative to ``root``; headers found outside it (numpy's) are left out;
    ToolError for a quoted include found nowhere."""
    seen: set[str] = set()
    todo = [os.path.normpath(s) for s in sources]
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        with open(os.path.join(root, rel), encoding="utf-8") as fh:
            text = fh.read()
        for name in _INCLUDE.findall(text):
            for d in (os.path.dirname(rel), *include_dirs):
                full = os.path.normpath(os.path.join(root, d, name))  # an absolute d stays absolute
                if os.path.isfile(full):
                    inside = os.path.relpath(full, root)
                    if not inside.startswith(os.pardir + os.sep):
                        todo.append(inside)
                    break
            else:
                raise ToolError(f"{rel} includes \"{name}\", found in none of {rel}'s folder, {list(include_dirs)}")
    return seen


#: the fast tests that pin the law, the observer and the FCI rules (by hand-computed values, analytic
#: responses and the slow reference of the lean step)
NUMPY_TESTS = ["test/unit/core/test_law_pinned.py", "test/unit/core/test_observer.py", "test/unit/fci/test_fci.py",
               "test/unit/core/test_lean_step.py"]
#: the compiled path: the same, with the test that loads every kernel (and fails when one is not built);
#: a mutant these do not kill then meets test_compiled.py (every kernel against its numpy reference)
C_TESTS = NUMPY_TESTS + ["test/unit/core/test_compiled.py::test_the_kernels_are_built"]
C_TESTS_THEN = ["test/unit/core/test_compiled.py"]


@dataclass(frozen=True)
class Mutation:
    key: str            # short name, shared by the numpy and the C version of one mutation
    label: str
    path: str           # "numpy" or "c"
    file: str
    pairs: tuple        # ((old, new), ...): each old must occur exactly once (in the text as edited so far)


def _m(key, label, path, file, *pairs):
    return Mutation(key, label, path, file, tuple(pairs))


#: the nine mutations of docs/testing.md §1 (issue 9), each on both paths
DOCUMENTED = ("surface-no-e", "gamma-swap", "beta-half", "beta-half-surface", "shaping-sign", "K-frozen",
              "adapt-norm-E", "h-norm-E", "L-order")

MUTATIONS = [
    # -- the law (Eqs. 20, 25-30) -------------------------------------------------------------------------
    _m("surface-no-e", "surface without its linear e term", "numpy", ADBSMC,
       ("_add(self._e, self._sig_e, out=s)", "np.copyto(s, self._sig_e)")),
    _m("surface-no-e", "surface without its linear e term", "c", LAW_H,
       ("double s = (B[i] + W[n2 + i]) + W[n2 + n + i];", "double s = W[n2 + i] + W[n2 + n + i];")),
    _m("gamma-swap", "γ1 and γ2 swapped in |e|^(γ−1), |ė|^(γ−1) (surface and shaping)", "numpy", ADBSMC,
       ("_power(abs_pow, self._exp_E, out=abs_pow)", "_power(abs_pow, self._exp_E[::-1], out=abs_pow)")),
    _m("gamma-swap", "γ1 and γ2 swapped in |e|^(γ−1), |ė|^(γ−1) (surface and shaping)", "c", LAW_H,
       ("double A = pow(fabs(Ei), c->exp_E[i]);", "double A = pow(fabs(Ei), c->exp_E[(i + n) % n2]);")),
    _m("beta-half", "β halved (surface and shaping term)", "numpy", ADBSMC,
       ("alpha, beta = np.broadcast_to(p.alpha, (n,)), np.broadcast_to(p.beta, (n,))",
        "alpha, beta = np.broadcast_to(p.alpha, (n,)), 0.5 * np.broadcast_to(p.beta, (n,))")),
    _m("beta-half", "β halved (surface and shaping term)", "c", LAW_H,
       ("W[n2 + i] = (Ei * A) * c->alpha_beta[i];", "W[n2 + i] = (Ei * A) * c->alpha_beta[i] * (i < n ? 1.0 : 0.5);"),
       ("double coef_de = W[i] * c->neg_shape1[i] - c->shape0[i];",
        "double coef_de = 2.0 * (W[i] * c->neg_shape1[i] - c->shape0[i]);")),
    _m("beta-half-surface", "β halved in the surface only", "numpy", ADBSMC,
       ("sig *= self._alpha_beta", "sig *= self._alpha_beta * np.repeat([1.0, 0.5], self.n)")),
    _m("beta-half-surface", "β halved in the surface only", "c", LAW_H,
       ("W[n2 + i] = (Ei * A) * c->alpha_beta[i];", "W[n2 + i] = (Ei * A) * c->alpha_beta[i] * (i < n ? 1.0 : 0.5);")),
    _m("shaping-sign", "shaping term's sign flipped", "numpy", ADBSMC,
       ("_add(self._ddq_d, self._fal_terms_de, out=v)", "np.subtract(self._ddq_d, self._fal_terms_de, out=v)")),
    _m("shaping-sign", "shaping term's sign flipped", "c", LAW_H,
       ("v[i] = ((KI(ddq_d, i) + coef_de * W[2 * n2 + i])", "v[i] = ((KI(ddq_d, i) - coef_de * W[2 * n2 + i])")),
    _m("K-frozen", "K̂ frozen (no adaptation)", "numpy", ADBSMC,
       ("if dt > 0.0:  # Eq. 27", "if False:  # Eq. 27")),
    _m("K-frozen", "K̂ frozen (no adaptation)", "c", LAW_H,
       ("if (dt > 0.0) { /* Eq. 27", "if (0) { /* Eq. 27")),
    _m("adapt-norm-E", "‖E‖ⁱ → ‖E‖ in the adaptive law", "numpy", ADBSMC,
       ("k0 = k0 * d0 + (1.0 - d0) * norm_s / e0", "k0 = k0 * d0 + (1.0 - d0) * (norm_s * norm_E) / e0"),
       ("(norm_s * norm_E ** 2) / e2", "(norm_s * norm_E) / e2")),
    _m("adapt-norm-E", "‖E‖ⁱ → ‖E‖ in the adaptive law", "c", LAW_H,
       ("(1.0 - d0) * norm_s / c->eps[0]", "(1.0 - d0) * (norm_s * norm_E) / c->eps[0]"),
       ("(norm_s * pow(norm_E, 2.0)) / c->eps[2]", "(norm_s * norm_E) / c->eps[2]")),
    _m("h-norm-E", "‖E‖² → ‖E‖ in ĥ (Eq. 26)", "numpy", ADBSMC,
       ("h_hat = k0 + k1 * norm_E + k2 * norm_E ** 2", "h_hat = k0 + k1 * norm_E + k2 * norm_E")),
    _m("h-norm-E", "‖E‖² → ‖E‖ in ĥ (Eq. 26)", "c", LAW_H,
       ("k2 * pow(norm_E, 2.0); /* Eq. 26 */", "k2 * norm_E; /* Eq. 26 */")),
    _m("L-order", "L = M⁻¹X⁻¹ instead of X⁻¹M⁻¹", "numpy", OBS,
       ("W.dot(d, out=w)\n            M.dot(w, out=d)", "M.dot(d, out=w)\n            W.dot(w, out=d)")),
    _m("L-order", "L = M⁻¹X⁻¹ instead of X⁻¹M⁻¹", "c", LAW_H,
       # z+ = r + (M + dt X⁻¹)⁻¹ M (z − r): w = M (z − r) before the solve, z+ = r + w after it
       ("w[i] = z[i] - r[i];\n            }",
        "w[i] = z[i] - r[i];\n            }\n            {\n                double t[KMAXN];\n"
        "                for (ptrdiff_t i = 0; i < n; i++) {\n                    double a = 0.0;\n"
        "                    for (ptrdiff_t j = 0; j < n; j++)\n                        a += KM(M, i, j) * w[j];\n"
        "                    t[i] = a;\n                }\n"
        "                for (ptrdiff_t i = 0; i < n; i++)\n                    w[i] = t[i];\n            }"),
       ("acc += KM(M, i, j) * w[j];", "acc += (i == j ? 1.0 : 0.0) * w[j];")),
    # -- the law beyond the nine -------------------------------------------------------------------------
    _m("fal-zone", "fal's linear zone inverted (max(|x|, δ) → min(|x|, δ))", "numpy", ADBSMC,
       ("_maximum(fal_pow, self._delta_vec, out=fal_pow)", "np.minimum(fal_pow, self._delta_vec, out=fal_pow)")),
    _m("fal-zone", "fal's linear zone inverted (max(|x|, δ) → min(|x|, δ))", "c", LAW_H,
       ("if (af < dl)\n            af = dl;", "if (af > dl)\n            af = dl;")),
    _m("k-dropped", "constant reaching gain k dropped (k + ĥ → ĥ)", "numpy", ADBSMC,
       ("self._coef_s.fill(-self.reaching_sign * (self._k + h_hat))", "self._coef_s.fill(-self.reaching_sign * h_hat)")),
    _m("k-dropped", "constant reaching gain k dropped (k + ĥ → ĥ)", "c", LAW_H,
       ("-c->sigma * (c->k + h_hat)", "-c->sigma * h_hat")),
    _m("cs-dropped", "linear reaching term −c s dropped", "numpy", ADBSMC,
       ("        v += reach_lin\n", "        v += 0.0 * reach_lin\n")),
    _m("cs-dropped", "linear reaching term −c s dropped", "c", LAW_H,
       (") + B[n2 + i] * c->neg_sigma_c[i];", ");")),
    _m("gravity-sign", "robot adds gravity: τ + G sent instead of τ − G", "numpy", BASE,
       ("tau = np.subtract(tau_full, G) if self.robot_adds_gravity", "tau = np.add(tau_full, G) if self.robot_adds_gravity")),
    _m("gravity-sign", "robot adds gravity: τ + G sent instead of τ − G", "c", COMMON_H,
       ("double v = io->rag ? io->tau[i] - KI(io->G, i) : io->tau[i];",
        "double v = io->rag ? io->tau[i] + KI(io->G, i) : io->tau[i];")),
    _m("applied-gravity", "applied torque without gravity back (τ_sent − G instead of + G)", "numpy", BASE,
       ("np.add(tau_sent, st.G_last, out=st.tau_last)", "np.subtract(tau_sent, st.G_last, out=st.tau_last)")),
    _m("applied-gravity", "applied torque without gravity back (τ_sent − G instead of + G)", "c", BIND_LAWS,
       ("tl[i] = rag ? KI(s, i) + KI(G, i) : KI(s, i);", "tl[i] = rag ? KI(s, i) - KI(G, i) : KI(s, i);")),
    _m("finite-check", "non-finite torque not detected", "numpy", BASE,
       ("np.isfinite(tau, out=self._finite)", "self._finite.fill(True)")),
    _m("finite-check", "non-finite torque not detected", "c", COMMON_H,
       ("if (!isfinite(v))\n            ok = 0;", "if (0)\n            ok = 0;")),
    # -- the observer (Eqs. 11-13, implicit Euler) -----------------------------------------------------------
    _m("obs-implicit", "implicit-Euler term dt X⁻¹ dropped from M + dt X⁻¹", "numpy", MODELS,
       ("return np.linalg.inv(self.mass_matrix(q) + np.diag(c * d))", "return np.linalg.inv(self.mass_matrix(q))")),
    _m("obs-implicit", "implicit-Euler term dt X⁻¹ dropped from M + dt X⁻¹", "c", LAW_H,
       ("double d = KM(M, j, j) + dt * Xinv[j];", "double d = KM(M, j, j);")),
    _m("obs-p-sign", "p = X⁻¹q̇ added to r instead of subtracted", "numpy", OBS,
       ("            r -= p\n", "            r += p\n")),
    _m("obs-p-sign", "p = X⁻¹q̇ added to r instead of subtracted", "c", LAW_H,
       ("r[i] = (KI(io->nle, i) - KI(sp->tau_applied, i)) - Xinv[i] * KI(dq, i);",
        "r[i] = (KI(io->nle, i) - KI(sp->tau_applied, i)) + Xinv[i] * KI(dq, i);")),
    _m("obs-xi-no-p", "ξ̂ = z instead of z + X⁻¹q̇", "numpy", OBS,
       ("return _add(z, p, out=st.xi_hat)", "return _add(z, 0.0 * p, out=st.xi_hat)")),
    _m("obs-xi-no-p", "ξ̂ = z instead of z + X⁻¹q̇", "c", LAW_H,
       ("xi[i] = z[i] + Xinv[i] * KI(dq, i);", "xi[i] = z[i];")),
    _m("obs-no-tau", "the observer ignores the applied torque", "numpy", OBS,
       ("r = _subtract(nle, tau_applied, out=self._r)", "r = _subtract(nle, 0.0 * tau_applied, out=self._r)")),
    _m("obs-no-tau", "the observer ignores the applied torque", "c", LAW_H,
       ("r[i] = (KI(io->nle, i) - KI(sp->tau_applied, i))", "r[i] = (KI(io->nle, i) - 0.0 * KI(sp->tau_applied, i))")),
    _m("obs-cholesky", "Cholesky diagonal: d += L² instead of d −= L²", "c", LAW_H,
       ("d -= L[j * n + k] * L[j * n + k];", "d += L[j * n + k] * L[j * n + k];")),
    _m("obs-backsub", "back substitution: v += instead of v −=", "c", LAW_H,
       ("v -= L[k * n + i] * w[k];", "v += L[k * n + i] * w[k];")),
    # -- the FCI rules --------------------------------------------------------------------------------------
    _m("fci-rate-sign", "rate limiter steps away from the command (τ_sent − clip)", "numpy", RULES,
       ("sent = s.tau_sent + np.clip(delta,", "sent = s.tau_sent - np.clip(delta,")),
    _m("fci-rate-sign", "rate limiter steps away from the command (τ_sent − clip)", "c", FCI_H,
       ("sent[i] + k_clip(KI(cmd, i) - sent[i], -dtau, dtau)", "sent[i] - k_clip(KI(cmd, i) - sent[i], -dtau, dtau)")),
    _m("fci-rate-bound", "torque-rate bound doubled in the check", "numpy", RULES,
       ("np.any(np.abs(delta) > limit)", "np.any(np.abs(delta) > 2.0 * limit)")),
    _m("fci-rate-bound", "torque-rate bound doubled in the check", "c", FCI_H,
       ("fabs(KI(cmd, i) - sent[i]) > limit", "fabs(KI(cmd, i) - sent[i]) > 2.0 * limit")),
    _m("fci-rate-clip", "rate limiter clips to 2 τ̇_max·dt", "numpy", RULES,
       ("np.clip(delta, -self._dtau_max, self._dtau_max)", "np.clip(delta, -2.0 * self._dtau_max, 2.0 * self._dtau_max)")),
    _m("fci-rate-clip", "rate limiter clips to 2 τ̇_max·dt", "c", FCI_H,
       ("k_clip(KI(cmd, i) - sent[i], -dtau, dtau)", "k_clip(KI(cmd, i) - sent[i], -2.0 * dtau, 2.0 * dtau)")),
    _m("fci-no-discontinuity", "without the limiter the rate is clipped instead of raising", "numpy", RULES,
       ("            if self.params.rate_limiter:\n", "            if True:\n")),
    _m("fci-no-discontinuity", "without the limiter the rate is clipped instead of raising", "c", FCI_H,
       ("if (over && !io->rate_limiter)", "if (0)")),
    _m("fci-reflex-lower", "joint reflex at the contact (lower) threshold", "numpy", RULES,
       ("not np.all(np.abs(tau_hat) <= self._upper)", "not np.all(np.abs(tau_hat) <= self._lower)")),
    _m("fci-reflex-lower", "joint reflex at the contact (lower) threshold", "c", FCI_H,
       ("!(fabs(KI(th, i)) <= c->reflex_upper[i])", "!(fabs(KI(th, i)) <= c->reflex_lower[i])")),
    _m("fci-reflex-high", "joint reflex threshold raised by 20 %", "numpy", RULES,
       ("not np.all(np.abs(tau_hat) <= self._upper)", "not np.all(np.abs(tau_hat) <= 1.2 * self._upper)")),
    _m("fci-reflex-high", "joint reflex threshold raised by 20 %", "c", FCI_H,
       ("!(fabs(KI(th, i)) <= c->reflex_upper[i])", "!(fabs(KI(th, i)) <= 1.2 * c->reflex_upper[i])")),
    _m("fci-cart-reflex", "cartesian reflex at the contact (lower) threshold", "numpy", RULES,
       ("not np.all(np.abs(w_hat) <= self._c_upper)", "not np.all(np.abs(w_hat) <= self._c_lower)")),
    _m("fci-cart-reflex", "cartesian reflex at the contact (lower) threshold", "c", FCI_H,
       ("!(fabs(KI(wh, i)) <= c->cartesian_upper[i])", "!(fabs(KI(wh, i)) <= c->cartesian_lower[i])")),
    _m("fci-contact", "joint contact flag at the reflex (upper) threshold", "numpy", RULES,
       ("contact = ~(np.abs(tau_hat) <= self._lower)", "contact = ~(np.abs(tau_hat) <= self._upper)")),
    _m("fci-contact", "joint contact flag at the reflex (upper) threshold", "c", FCI_H,
       ("!(fabs(KI(th, i)) <= c->reflex_lower[i]) : 0;", "!(fabs(KI(th, i)) <= c->reflex_upper[i]) : 0;")),
    _m("fci-speed-signed", "joint speed limit checked on the signed q̇, not its magnitude", "numpy", RULES,
       ("np.all(np.abs(dq) <= self._dq_max)", "np.all(dq <= self._dq_max)")),
    _m("fci-speed-signed", "joint speed limit checked on the signed q̇, not its magnitude", "c", FCI_H,
       ("!(fabs(KI(dq, i)) <= c->dq_max[i])", "!(KI(dq, i) <= c->dq_max[i])")),
    _m("fci-qmin", "lower joint limits not checked", "numpy", RULES,
       ("if not np.all((q >= self._q_min) & (q <= self._q_max)):", "if not np.all(q <= self._q_max):")),
    _m("fci-qmin", "lower joint limits not checked", "c", FCI_H,
       ("!(KI(q, i) >= c->q_min[i] && KI(q, i) <= c->q_max[i])", "!(KI(q, i) <= c->q_max[i])")),
    _m("fci-tau-max", "τ_max clamp at 2 τ_max", "numpy", RULES,
       ("np.clip(sent, -self._tau_max, self._tau_max)", "np.clip(sent, -2.0 * self._tau_max, 2.0 * self._tau_max)")),
    _m("fci-tau-max", "τ_max clamp at 2 τ_max", "c", FCI_H,
       ("k_clip(s[i], -c->tau_max[i], c->tau_max[i])", "k_clip(s[i], -2.0 * c->tau_max[i], 2.0 * c->tau_max[i])")),
    _m("fci-sent-clamped", "the rate rule's memory is the clamped torque, not the command as sent", "numpy", RULES,
       ("s.tau_sent[:] = sent", "s.tau_sent[:] = tau")),
    _m("fci-sent-clamped", "the rate rule's memory is the clamped torque, not the command as sent", "c", FCI_H,
       ("sent[i] = s[i];", "sent[i] = t;")),
    _m("fci-clamp-count", "clamped cycles not counted", "numpy", RULES,
       ("if np.any(tau != sent):", "if False:")),
    _m("fci-clamp-count", "clamped cycles not counted", "c", FCI_H,
       ("if (t != s[i])\n            code |= 64;", "if (0)\n            code |= 64;")),
    _m("fci-non-finite", "a non-finite command passes", "numpy", RULES,
       ("return bool(np.isfinite(cmd).all()), cmd", "return True, cmd"),
       ('if not np.isfinite(tau).all():  # pragma: no cover', 'if False:  # pragma: no cover')),
    _m("fci-non-finite", "a non-finite command passes", "c", FCI_C,
       ("if (!isfinite(KI(io.command, i)))\n            return PyLong_FromLong(-1);",
        "if (0)\n            return PyLong_FromLong(-1);")),
]

# the pytest plugin of each run: what the session imported, written at its end (KERNELS: the extensions)
PROBE = '''
import json, os, sys

KERNELS = %r


def pytest_sessionfinish(session, exitstatus):
    pkg = sys.modules.get("adbsmc_ros")
    loaded = {m: getattr(sys.modules.get(m), "__file__", None) for m in KERNELS}
    with open(os.environ["LAW_MUTATIONS_PROBE"], "w") as fh:
        json.dump({"package": getattr(pkg, "__file__", None), "loaded": loaded}, fh)
'''


class ToolError(Exception):
    """A pattern, a build, the baseline or the path check failed: exit 2."""


def apply(text: str, m: Mutation) -> str:
    """The mutated text; ToolError when a pattern does not occur exactly once (or changes nothing)."""
    for old, new in m.pairs:
        count = text.count(old)
        if count != 1 or old == new:
            raise ToolError(f"mutation {m.key} ({m.path}): pattern {old!r} occurs {count} times in {m.file} "
                            f"(must be exactly once: update the pattern after a rewrite)")
        text = text.replace(old, new)
    return text


def check_patterns(mutations=None, repo=REPO) -> list[str]:
    """Every problem with the mutation list (default: MUTATIONS) against the sources at ``repo`` ([] when
    all apply)."""
    mutations = MUTATIONS if mutations is None else mutations
    problems = []
    seen = set()
    for m in mutations:
        if (m.key, m.path) in seen:
            problems.append(f"mutation {m.key} ({m.path}) listed twice")
        seen.add((m.key, m.path))
        try:
            with open(os.path.join(repo, m.file), encoding="utf-8") as fh:
                apply(fh.read(), m)
        except (ToolError, OSError) as exc:
            problems.append(str(exc))
    for key in DOCUMENTED:
        for path in ("numpy", "c"):
            if (key, path) not in seen:
                problems.append(f"documented mutation {key} has no {path} version")
    return problems


def dependents(rel: str, root: str) -> list[str]:
    """The extension modules (setup.py's, at ``root``) whose compile reads ``rel``: a source or a header it
    includes, directly or through another header."""
    rel = os.path.normpath(rel)
    return [mod for mod, (sources, dirs) in extensions(root).items() if rel in includes(root, sources, dirs)]


def so_path(tmp: str, mod: str) -> str | None:
    """The built extension module of the copy (None: not built)."""
    folder = os.path.join(tmp, *mod.split(".")[:-1])
    leaf = mod.split(".")[-1] + "."
    for f in os.listdir(folder):
        if f.startswith(leaf) and f.endswith(".so"):
            return os.path.join(folder, f)
    return None


def built_files(tmp: str, mod: str) -> list[str]:
    """Every built file of extension ``mod`` in the copy: the in-place one and setuptools' own in build/
    (which --inplace copies back, its time kept: left there, an old one would stand in for a failed build)."""
    parts = mod.split(".")
    pattern = os.path.join(*parts[:-1], parts[-1] + ".*so")
    return glob.glob(os.path.join(tmp, pattern)) + glob.glob(os.path.join(tmp, "build", "*", pattern))


def build(tmp: str, mods: list[str]) -> tuple[float, str]:
    """Delete every built file of ``mods`` (in place and in build/) and rebuild (setup.py build_ext --inplace
    in the copy); returns the build's start time and its output. The extensions are optional in setup.py: a
    failure is found by the missing file."""
    for mod in mods:
        for f in built_files(tmp, mod):
            os.remove(f)
    t0 = time.time()
    res = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=tmp,
                         capture_output=True, text=True, timeout=900)
    log = f"{res.stdout[-2000:]}{res.stderr[-4000:]}"
    missing = [mod for mod in mods if so_path(tmp, mod) is None]
    if res.returncode or missing:
        raise ToolError(f"build failed ({', '.join(missing) or 'setup.py'}):\n{log}")
    return t0, log


def run_tests(tmp: str, path: str, tests: list[str], fresh: tuple | None) -> list[str]:
    """Run ``tests`` in the copy on ``path``; returns the failed test ids ([] passed). ToolError when the
    session did not run the copy on the intended path (``fresh`` = (build start, the mutant's extension
    modules, the build's output): those must have been loaded, built after that time)."""
    probe = os.path.join(tmp, "probe.json")
    if os.path.exists(probe):
        os.remove(probe)
    env = dict(os.environ, PYTHONPATH=tmp + os.pathsep + os.environ.get("PYTHONPATH", ""),
               LAW_MUTATIONS_PROBE=probe, ADBSMC_COMPILED="0" if path == "numpy" else "1")
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                          "-p", "_law_mutations_probe", "--tb=no", "-rfE", *tests], cwd=tmp, env=env,
                         capture_output=True, text=True, timeout=1800)
    if res.returncode not in (0, 1):  # 2-5: interrupted, internal error, usage error, nothing collected
        raise ToolError(f"pytest exited {res.returncode}:\n{res.stdout[-3000:]}{res.stderr[-3000:]}")
    try:
        seen = json.load(open(probe, encoding="utf-8"))
    except OSError as exc:
        raise ToolError(f"the session wrote no probe ({exc})") from exc
    if not (seen["package"] or "").startswith(tmp + os.sep):
        raise ToolError(f"the session imported adbsmc_ros from {seen['package']}, not the copy {tmp}")
    for mod, f in seen["loaded"].items():
        if path == "numpy" and f is not None:
            raise ToolError(f"numpy run loaded the kernel {mod} ({f})")
        if path == "c":
            if f is None or not f.startswith(tmp + os.sep):
                raise ToolError(f"compiled run did not load {mod} from the copy (loaded: {f})")
            # st_ctime, not the mtime: --inplace copies the built file with its mtime cut to whole seconds
            # (distutils' copy_file), earlier than the build's start when the build took under a second
            if fresh is not None and mod in fresh[2] and os.stat(f).st_ctime < fresh[0]:
                raise ToolError(f"compiled run loaded a stale {mod} ({f} older than the mutant's build); "
                                f"the build said:\n{fresh[1]}")
    # a failed test, or an error in a test's fixture (e.g. a module-scoped run the mutant breaks)
    failed = [ln.split(" ")[1] for ln in res.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    if res.returncode == 1 and not failed:
        raise ToolError(f"pytest failed without a FAILED or ERROR line:\n{res.stdout[-3000:]}")
    return failed


def copy_tree(tmp: str) -> None:
    for sub in ("adbsmc_ros", "sim_bridge", "config", "test"):
        shutil.copytree(os.path.join(REPO, sub), os.path.join(tmp, sub),
                        ignore=shutil.ignore_patterns("__pycache__", "data", "*.so", "*.egg-info"))
    for f in ("pytest.ini", "setup.py"):
        shutil.copy(os.path.join(REPO, f), tmp)
    with open(os.path.join(tmp, "_law_mutations_probe.py"), "w", encoding="utf-8") as fh:
        fh.write(PROBE % (list(extensions(tmp)),))


def killers(failed: list[str]) -> str:
    """'test_x.py (n)' per file, the files in order."""
    files: dict[str, int] = {}
    for f in failed:
        name = os.path.basename(f.split("::")[0])
        files[name] = files.get(name, 0) + 1
    return ", ".join(f"{k} ({v})" for k, v in files.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--path", choices=("numpy", "c", "both"), default="both")
    ap.add_argument("--only", nargs="+", metavar="KEY", help="only these mutations (keys: --list)")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--check", action="store_true", help="only check that every pattern occurs once")
    args = ap.parse_args(argv)
    problems = check_patterns()
    if args.list:
        for m in MUTATIONS:
            print(f"{m.path:5} {m.key:22} {m.file:40} {m.label}")
    if problems:
        for p in problems:
            print("ERROR:", p, file=sys.stderr)
        return 2
    if args.check or args.list:
        print(f"{len(MUTATIONS)} mutations, every pattern found exactly once")
        return 0
    if args.only:
        unknown = set(args.only) - {m.key for m in MUTATIONS}
        if unknown:
            print("ERROR: unknown mutation(s):", ", ".join(sorted(unknown)), file=sys.stderr)
            return 2
    # a SIGTERM (make interrupted, a CI timeout) unwinds: the copy is removed, the running pytest killed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    todo = [m for m in MUTATIONS if (args.path in ("both", m.path)) and (not args.only or m.key in args.only)]
    paths = [p for p in ("numpy", "c") if any(m.path == p for m in todo)]
    t_start = time.time()
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="law_mutations_") as tmp:
            copy_tree(tmp)
            if "c" in paths:
                build(tmp, list(extensions(tmp)))
            for path in paths:  # the unmutated copy must pass, on the path it is run on
                failed = run_tests(tmp, path, NUMPY_TESTS if path == "numpy" else C_TESTS + C_TESTS_THEN, None)
                if failed:
                    raise ToolError(f"the unmutated sources fail on the {path} path: {', '.join(failed)}")
                print(f"baseline {path}: passed ({time.time() - t_start:.0f} s)", flush=True)
            for m in sorted(todo, key=lambda m: m.path != "numpy"):
                target = os.path.join(tmp, m.file)
                original = open(target, encoding="utf-8").read()
                t0 = time.time()
                try:
                    with open(target, "w", encoding="utf-8") as fh:
                        fh.write(apply(original, m))
                    mods = dependents(m.file, tmp) if m.path == "c" else []
                    built = (*build(tmp, mods), mods) if m.path == "c" else None
                    failed = run_tests(tmp, m.path, NUMPY_TESTS if m.path == "numpy" else C_TESTS, built)
                    if m.path == "c" and not failed:
                        failed = run_tests(tmp, m.path, C_TESTS_THEN, built)
                finally:
                    with open(target, "w", encoding="utf-8") as fh:
                        fh.write(original)
                    if m.path == "c":  # the next build restores them from the original source
                        for mod in dependents(m.file, tmp):
                            for f in built_files(tmp, mod):
                                os.remove(f)
                outcome = f"killed: {killers(failed)}" if failed else "SURVIVED"
                rows.append((m, outcome, time.time() - t0))
                print(f"{m.path:5} {m.key:22} {outcome} ({time.time() - t0:.0f} s)", flush=True)
    except ToolError as exc:
        print("ERROR:", exc, file=sys.stderr)
        return 2
    wall = time.time() - t_start
    print("\n| mutation | path | result |\n|---|---|---|")
    for m, outcome, _ in rows:
        label = m.label.replace("|", "\\|")
        print(f"| {label} (`{m.key}`) | {'numpy' if m.path == 'numpy' else 'C'} | {outcome} |")
    for path in paths:
        mine = [o for m, o, _ in rows if m.path == path]
        print(f"{path}: {sum(o.startswith('killed') for o in mine)} of {len(mine)} killed")
    print(f"wall time {wall:.0f} s")
    return 0 if all(o.startswith("killed") for _, o, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

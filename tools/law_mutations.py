#!/usr/bin/env python3
"""Apply each hand-written mutation of the ADBSMC law (issue 9) to a scratch copy of the package, run
the fast law tests against it, and report which tests kill it. The tree itself is never modified:
the sources (package, sim_bridge, config, test) are copied to a temporary folder and the tests run
there, with that folder first on sys.path (the check below asserts the mutated copy was imported).

    .venv/bin/python tools/law_mutations.py [pytest files...]   (default: test/unit/core/test_law_pinned.py)
"""
import os
import shutil
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CTRL, OBS = "adbsmc_ros/core/controllers.py", "adbsmc_ros/core/observer.py"
MUTATIONS = [
    ("surface without its linear e term", CTRL, "return e + p.alpha * sig(e, p.gamma1)", "return p.alpha * sig(e, p.gamma1)"),
    ("gamma1/gamma2 swapped", CTRL, "p.alpha * sig(e, p.gamma1) + p.beta * sig(de, p.gamma2)",
     "p.alpha * sig(e, p.gamma2) + p.beta * sig(de, p.gamma1)"),
    ("beta halved (surface and shaping)", CTRL, "p.beta * sig(de, p.gamma2)", "0.5 * p.beta * sig(de, p.gamma2)",
     "/ (p.beta * p.gamma2)", "/ (0.5 * p.beta * p.gamma2)"),
    ("beta halved in the surface only", CTRL, "p.beta * sig(de, p.gamma2)", "0.5 * p.beta * sig(de, p.gamma2)"),
    ("shaping term sign flipped", CTRL, "- M @ shaping", "+ M @ shaping"),
    ("K_hat frozen (no adaptation)", CTRL, "        if dt > 0.0:\n            u = norm_s", "        if False:\n            u = norm_s"),
    ("||E||^i -> ||E|| in the adaptive law", CTRL, "norm_E ** np.arange(3)", "norm_E * np.ones(3)"),
    ("||E||^2 -> ||E|| in h_hat (Eq. 26)", CTRL, "st.K_hat[2] * norm_E**2", "st.K_hat[2] * norm_E"),
    ("L = M^-1 X^-1 instead of X^-1 M^-1", OBS, "self.X_inv[:, None] * np.linalg.inv(M)", "np.linalg.inv(M) * self.X_inv[None, :]"),
]


def main(argv):
    tests = argv or ["test/unit/core/test_law_pinned.py"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, rel, *pairs in MUTATIONS:
            for sub in ("adbsmc_ros", "sim_bridge", "config", "test"):
                shutil.rmtree(os.path.join(tmp, sub), ignore_errors=True)
                shutil.copytree(os.path.join(REPO, sub), os.path.join(tmp, sub),
                                ignore=shutil.ignore_patterns("__pycache__", "data"))
            shutil.copy(os.path.join(REPO, "pytest.ini"), tmp)
            path = os.path.join(tmp, rel)
            text = open(path, encoding="utf-8").read()
            for old, new in zip(pairs[::2], pairs[1::2]):
                if text.count(old) != 1:
                    rows.append((label, "NOT APPLIED (pattern not found once: the code changed)"))
                    break
                text = text.replace(old, new)
            else:
                open(path, "w", encoding="utf-8").write(text)
                env = dict(os.environ, PYTHONPATH=tmp + os.pathsep + os.environ.get("PYTHONPATH", ""))
                res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--tb=no",
                                      "-rf", *tests], cwd=tmp, env=env, capture_output=True, text=True, timeout=900)
                failed = [ln.split(" ")[1] for ln in res.stdout.splitlines() if ln.startswith("FAILED ")]
                check = subprocess.run([sys.executable, "-c", "import adbsmc_ros, sys; print(adbsmc_ros.__file__)"],
                                       cwd=tmp, env=env, capture_output=True, text=True).stdout.strip()
                assert check.startswith(tmp), f"the mutated copy was not imported ({check})"
                rows.append((label, ("KILLED by " + ", ".join(failed)) if res.returncode else "SURVIVED"))
    for label, outcome in rows:
        print(f"| {label} | {outcome} |")
    return 0 if all(o.startswith("KILLED") for _, o in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

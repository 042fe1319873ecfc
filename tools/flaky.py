#!/usr/bin/env python3
"""Run the graph tests N times, each time in a fresh pytest session, and tell which ones did not pass
every time (issue 23: check a test before landing it). ``make flaky N=5 TESTS=test/graph/test_faults.py``.

A fresh session per repetition, not a repeated item in one session: a graph test file's module-scoped
fixture (one graph run read by several tests) is then rebuilt every time, so each repetition runs the
nodes again, as ``make test`` would. The outcome of every test in every run comes from pytest's own JUnit
XML report.

    .venv/bin/python tools/flaky.py [-n N] [-m MARKEXPR] [TESTS ...] [-- PYTEST_ARGS ...]

Exit status: 0 every selected test passed (or was skipped) in every run, 1 otherwise, 2 nothing selected.
docs/testing.md, "Repeating a test (make flaky)".
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def outcomes(xml_path: str) -> dict[str, str]:
    """test id -> passed / failed / error / skipped, from a JUnit XML report."""
    out = {}
    for case in ET.parse(xml_path).getroot().iter("testcase"):
        tid = f"{case.get('classname')}::{case.get('name')}"
        kinds = {child.tag for child in case}
        out[tid] = ("failed" if "failure" in kinds else "error" if "error" in kinds
                    else "skipped" if "skipped" in kinds else "passed")
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=5, help="repetitions (default 5)")
    ap.add_argument("-m", default="graph", help="pytest marker expression (default: graph; '' for every test)")
    ap.add_argument("tests", nargs="*", default=["test"], help="test files or ids (default: test/)")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("-n must be >= 1")
    table: dict[str, list[str]] = {}
    t_all = time.time()
    with tempfile.TemporaryDirectory(prefix="flaky_") as tmp:
        for run in range(1, args.n + 1):
            xml = os.path.join(tmp, f"run{run}.xml")
            cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", f"--junitxml={xml}",
                   *(["-m", args.m] if args.m else []), *extra, *args.tests]
            t0 = time.time()
            res = subprocess.run(cmd, cwd=REPO)
            if res.returncode == 5:
                print(f"nothing selected by {' '.join(cmd[3:])}", file=sys.stderr)
                return 2
            got = outcomes(xml) if os.path.exists(xml) else {}
            for tid, kind in got.items():
                table.setdefault(tid, ["not run"] * (run - 1)).append(kind)
            for kinds in table.values():
                if len(kinds) < run:
                    kinds.append("not run")
            bad = sum(k in ("failed", "error") for k in got.values())
            print(f"== run {run}/{args.n}: {len(got)} tests, {bad} failed or errored, pytest exit "
                  f"{res.returncode}, {time.time() - t0:.0f} s", flush=True)
            if res.returncode not in (0, 1):  # interrupted or an internal error: a failed run as a whole
                table.setdefault(f"(pytest session, exit {res.returncode})", []).append("error")
    unstable = {tid: kinds for tid, kinds in table.items() if any(k not in ("passed", "skipped") for k in kinds)}
    print(f"\n{len(table)} tests x {args.n} runs in {time.time() - t_all:.0f} s")
    for tid, kinds in sorted(unstable.items()):
        ok = sum(k in ("passed", "skipped") for k in kinds)
        print(f"  {ok}/{args.n} passed  {tid}  ({', '.join(kinds)})")
    if not unstable:
        print("every test passed in every run")
    return 1 if unstable else 0


if __name__ == "__main__":
    sys.exit(main())

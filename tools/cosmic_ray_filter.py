#!/usr/bin/env python3
"""Mark the cosmic-ray jobs that are not about the control law as skipped (docs/testing.md).

    cosmic_ray_filter.py SESSION.sqlite [--law-only]

Skipped: operator replacements into bitwise, shift, modulo and floor-division operators (on float
arrays they raise TypeError or are killed at once; they only cost time on 2 cores), and mutants on
the lines of parameter declarations (``Param(...)``: defaults and bounds, validated by
test_params.py and pinned by the golden runs, not by the law's unit tests), of ``__all__``, of the
``LABELS`` table and of docstrings. With ``--law-only``: also every mutant of controllers.py outside
the ADBSMC law — the helpers sig/fal/sat, ``Controller.step``/``set_applied_torque`` and the ADBSMC
class are kept; the baselines (SMC, AISMC, T2F-SFOSMC, impedance, CTPD) are skipped, on 2 shared
cores the full run takes hours (test_controllers.py and the golden set cover the baselines).
"""
import ast
import re
import sys

from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import WorkerOutcome, WorkResult

OPS = re.compile(r"ReplaceBinaryOperator_\w+_(BitOr|BitAnd|BitXor|LShift|RShift|Mod|FloorDiv)$")


LAW = {"sig", "fal", "sat", "Controller", "ADBSMC", "ADBSMCState"}


def excluded_lines(path, law_only=False):
    tree = ast.parse(open(path, encoding="utf-8").read())
    lines = set()
    if law_only and path.endswith("controllers.py"):
        keep = set()
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name in LAW:
                keep.update(range(node.lineno, node.end_lineno + 1))
        lines.update(i for i in range(1, len(open(path, encoding="utf-8").read().splitlines()) + 2) if i not in keep)
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Param":
            lines.update(range(node.lineno, node.end_lineno + 1))
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) in ("__all__", "LABELS") for t in node.targets):
            lines.update(range(node.lineno, node.end_lineno + 1))
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            lines.update(range(node.lineno, node.end_lineno + 1))
    return lines


def main(session, law_only=False):
    skipped = 0
    cache = {}
    with use_db(session, WorkDB.Mode.open) as db:
        for item in db.pending_work_items:
            for m in item.mutations:
                path = str(m.module_path)
                lines = cache.setdefault(path, excluded_lines(path, law_only))
                if OPS.search(m.operator_name) or m.start_pos[0] in lines:
                    db.set_result(item.job_id, WorkResult(output="filtered (tools/cosmic_ray_filter.py)",
                                                          worker_outcome=WorkerOutcome.SKIPPED))
                    skipped += 1
                    break
    print(f"skipped {skipped} jobs")


if __name__ == "__main__":
    main(sys.argv[1], "--law-only" in sys.argv[2:])

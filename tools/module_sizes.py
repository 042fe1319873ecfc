"""Issue 24's size rules, checked with ``ast``: every module over 600 lines, every function over 80 lines
(its ``def`` to its last line, methods and nested functions included), every ``from X import _private``
across modules, in ``adbsmc_ros/`` and ``sim_bridge/``; and the size distribution of the commands' room
(docs/architecture.md, "The commands' room").

    .venv/bin/python tools/module_sizes.py [--room]

Exit status 0 always: a module over the bound may say why in its docstring (the list is for reading).
"""
from __future__ import annotations

import argparse
import ast
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("adbsmc_ros", "sim_bridge")
ROOM = ("commands", "studies", "regression", "bench", "graph", "report", "offline")
MODULE_MAX, FUNCTION_MAX = 600, 80
MODULE_BINS = (100, 200, 400, 600, 800)
FUNCTION_BINS = (20, 40, 80, 120, 200)


def functions(tree: ast.AST):
    """(name, lines) of every function and method in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.end_lineno - node.lineno + 1


def private_imports(tree: ast.AST):
    """(module, name) of every ``from module import _name`` (dunder names are not private)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield ("." * node.level) + (node.module or ""), alias.name


def bins(values, edges) -> list[int]:
    out = [0] * (len(edges) + 1)
    for v in values:
        out[sum(v >= e for e in edges)] += 1
    return out


def check(files) -> int:
    found = 0
    for path in files:
        src = path.read_text(encoding="utf-8")
        rel = path.relative_to(REPO)
        n = len(src.splitlines())
        tree = ast.parse(src, filename=str(rel))
        if n > MODULE_MAX:
            print(f"module   {n:5d}  {rel}")
            found += 1
        for name, lines in functions(tree):
            if lines > FUNCTION_MAX:
                print(f"function {lines:5d}  {rel}:{name}")
                found += 1
        for module, name in private_imports(tree):
            print(f"private         {rel}: from {module} import {name}")
            found += 1
    return found


def room(files) -> None:
    mods, funcs = [], []
    for path in files:
        src = path.read_text(encoding="utf-8")
        mods.append((len(src.splitlines()), path.relative_to(REPO)))
        funcs += [(lines, f"{path.relative_to(REPO)}:{name}") for name, lines in functions(ast.parse(src))]
    print(f"modules, lines: {len(mods)}, {sum(n for n, _ in mods)}")
    print("modules by lines <100/100-199/200-399/400-599/600-799/>=800:",
          " / ".join(map(str, bins([n for n, _ in mods], MODULE_BINS))))
    print("largest module:", max(mods)[1], max(mods)[0])
    print("functions by lines <20/20-39/40-79/80-119/120-199/>=200:",
          " / ".join(map(str, bins([n for n, _ in funcs], FUNCTION_BINS))))
    over = sorted((f for f in funcs if f[0] > FUNCTION_MAX), reverse=True)
    print("over 80 lines:", ", ".join(f"{name} {n}" for n, name in over) or "none")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--room", action="store_true", help="also the commands' room's size distribution")
    args = ap.parse_args(argv)
    files = sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))
    found = check(files)
    print(f"{found} finding(s) in {len(files)} modules of {', '.join(PACKAGES)}")
    if args.room:
        room(sorted([REPO / "adbsmc_ros" / "cli.py"] + [p for d in ROOM for p in (REPO / "adbsmc_ros" / d).rglob("*.py")]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""tools/law_mutations.py stays able to run: every pattern of every mutant occurs exactly once in today's
sources, every C mutant's file is built into an extension (so its rebuild takes the mutant), and a pattern
that a rewrite removed (or duplicated) is an error — exit 2 — not a silently skipped mutant.
Fast: reads the sources and runs the preprocessor's dependency listing (``cc -MM``) once per extension;
builds and runs no mutant (``make mutants`` runs them; docs/testing.md §1).
"""
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig

import pytest

from helpers.paths import REPO


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("law_mutations", os.path.join(REPO, "tools", "law_mutations.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def test_every_pattern_occurs_exactly_once_in_todays_sources(tool):
    assert tool.check_patterns() == []
    for m in tool.MUTATIONS:
        text = open(os.path.join(REPO, m.file), encoding="utf-8").read()
        for old, _ in m.pairs:
            assert text.count(old) == 1, (m.key, m.path, old)
        assert tool.apply(text, m) != text


def test_the_documented_mutations_exist_on_both_paths(tool):
    """docs/testing.md §1's nine mutations, each for the numpy reference and the C kernels."""
    have = {(m.key, m.path) for m in tool.MUTATIONS}
    assert len(tool.DOCUMENTED) == 9
    for key in tool.DOCUMENTED:
        assert (key, "numpy") in have and (key, "c") in have, key
    paths = {m.path for m in tool.MUTATIONS}
    assert paths == {"numpy", "c"}


def test_every_c_mutant_is_compiled_into_an_extension(tool):
    """A C mutant's file is an extension's source or included by one, so the tool's rebuild takes it; a
    numpy mutant's file is Python."""
    for m in tool.MUTATIONS:
        if m.path == "c":
            assert tool.dependents(m.file, REPO), m.file
        else:
            assert m.file.endswith(".py"), m.file


def test_the_rebuilt_extensions_are_those_whose_compile_reads_the_file(tool):
    """The tool's include closure (setup.py's sources and include dirs, quoted includes followed as the
    compiler does) against the compiler's own dependency list (``cc -MM``, an independent path): for every
    extension, the same files of the tree. So a mutated header rebuilds exactly the extensions it is
    compiled into (law_adbsmc.h both the per-call and the offline loop kernel)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler: the compiled path (and its mutants) cannot be built here")
    exts = tool.extensions(REPO)
    assert {"adbsmc_ros.core._kernels", "adbsmc_ros.fci._fci_kernels"} <= set(exts)
    for mod, (sources, dirs) in exts.items():
        flags = [f"-I{d}" for d in (*dirs, sysconfig.get_paths()["include"])]
        res = subprocess.run([cc, "-MM", *flags, *sources], cwd=REPO, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        deps = res.stdout.replace("\\\n", " ").split()
        ours = {os.path.normpath(d) for d in deps if not d.endswith(":") and not os.path.isabs(d)}
        assert tool.includes(REPO, sources, dirs) == ours, mod
    mutated = {m.file for m in tool.MUTATIONS if m.path == "c"}
    assert set(tool.dependents(tool.LAW_H, REPO)) == {"adbsmc_ros.core._kernels", "adbsmc_ros.offline._loop_kernels"}
    assert tool.dependents(tool.FCI_H, REPO) == ["adbsmc_ros.fci._fci_kernels"]
    assert mutated == {tool.LAW_H, tool.COMMON_H, tool.BIND_LAWS, tool.FCI_H, tool.FCI_C}


def test_a_quoted_include_found_nowhere_is_an_error(tool, tmp_path):
    (tmp_path / "a.c").write_text('#include "there.h"\n#include <stdio.h>\n')
    (tmp_path / "inc").mkdir()
    (tmp_path / "inc" / "there.h").write_text('#include "gone.h"\n')
    with pytest.raises(tool.ToolError, match="gone.h"):
        tool.includes(str(tmp_path), ["a.c"], ["inc"])
    (tmp_path / "inc" / "gone.h").write_text("/* found */\n")
    assert tool.includes(str(tmp_path), ["a.c"], ["inc"]) == {"a.c", "inc/there.h", "inc/gone.h"}


def test_a_mutants_rebuild_deletes_every_built_copy_of_its_extensions(tool, tmp_path):
    """The in-place file and setuptools' own in build/ (--inplace copies that one back: left there, an old
    one would stand in for a build that failed), and nothing of another extension."""
    name = "_fci_kernels.cpython-312-x86_64-linux-gnu.so"
    files = [tmp_path / "adbsmc_ros" / "fci" / name,
             tmp_path / "build" / "lib.linux-x86_64-cpython-312" / "adbsmc_ros" / "fci" / name]
    other = tmp_path / "adbsmc_ros" / "fci" / "_fci_kernels_extra.cpython-312-x86_64-linux-gnu.so"
    for f in (*files, other):
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b"")
    assert sorted(tool.built_files(str(tmp_path), "adbsmc_ros.fci._fci_kernels")) == sorted(map(str, files))


def test_a_pattern_that_no_longer_occurs_makes_the_tool_exit_2(tool, monkeypatch, capsys):
    gone = tool.Mutation("gone", "a rewritten line", "numpy", tool.ADBSMC, (("this text is not in the law", "x"),))
    twice = tool.Mutation("twice", "an ambiguous pattern", "numpy", tool.ADBSMC, (("import", "x"),))
    problems = tool.check_patterns([gone, twice])
    assert any("gone" in p and "occurs 0 times" in p for p in problems), problems
    assert any("twice" in p and "times" in p and "occurs 1 " not in p for p in problems), problems
    with pytest.raises(tool.ToolError, match="occurs 0 times"):
        tool.apply("some source", gone)
    monkeypatch.setattr(tool, "MUTATIONS", tool.MUTATIONS + [gone])
    assert tool.main(["--check"]) == 2
    assert "occurs 0 times" in capsys.readouterr().err
    monkeypatch.setattr(tool, "MUTATIONS", tool.MUTATIONS[:-1])
    assert tool.main(["--check"]) == 0

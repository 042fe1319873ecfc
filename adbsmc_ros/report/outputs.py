"""Writing a command's outputs: one clear error when the disk is full (or read-only, or gone).

Every command that writes files (``run``, ``compare``, ``golden record``, ``report``, ``render``, ``campaign``,
``tune``, ``bench``, ``soak``) writes them through this module: :func:`write_text`, :func:`write_json`,
:func:`save_figure`, or :func:`writing` around a writer of its own (a bag, a video). A file is written under
a temporary name and renamed when complete, so a file present under its name is complete; when a write
fails (``ENOSPC`` or any other :class:`OSError`) the half file is removed — and so is the file it was to
replace (a previous run's, which would be mistaken for this run's) — and :class:`OutputError` is raised,
naming the path, the reason and what was kept: the files this process completed before (:func:`kept`; a
command adds its own notes there, e.g. "the bag up to t = 3.2 s, readable as an unclosed bag").

:func:`adbsmc_ros.cli.main` catches it once, prints one line and exits with :data:`EXIT_CODE` (4, as the
recorder when its disk fills); no traceback. docs/commands.md, "Exit codes".
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil

__all__ = ["OutputError", "EXIT_CODE", "write_text", "write_json", "save_figure", "writing", "kept", "reset",
           "forget", "kept_text", "is_output_failure", "as_output_error", "makedirs", "partial_path", "reason_in_text",
           "reason_of"]

#: the exit code of a command whose outputs could not be written (the recorder's too)
EXIT_CODE = 4

#: errnos that only a write can raise: an OSError carrying one is an output failure wherever it comes from
WRITE_ERRNOS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EROFS, errno.EFBIG)
                         if e is not None)
#: how many kept entries the message lists by name (the rest are counted)
MAX_LISTED = 8

_KEPT: list[tuple[str, str]] = []  # (path, note) of what this process completed, in order


class OutputError(Exception):
    """An output could not be written: ``path``, ``reason`` (e.g. "No space left on device (errno 28)"),
    ``kept`` (the message's account of what was completed before)."""

    def __init__(self, path: str, reason: str, kept: str | None = None):
        self.path = os.path.abspath(path)
        self.reason = reason
        self.kept = kept_text(self.path) if kept is None else kept
        super().__init__(f"cannot write {self.path}: {reason}; kept: {self.kept}")


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno is not None:
        return f"{exc.strerror or os.strerror(exc.errno)} (errno {exc.errno})"
    return str(exc) or type(exc).__name__


def reset() -> None:
    """Forget what was kept (``cli.main`` calls it before each command)."""
    _KEPT.clear()


def kept(path: str, note: str | None = None) -> None:
    """Record ``path`` as complete (``note``: how to describe it, default its name)."""
    path = os.path.abspath(path)
    for i, (p, _n) in enumerate(_KEPT):
        if p == path:
            del _KEPT[i]
            break
    _KEPT.append((path, note or ""))


def forget(path: str) -> None:
    """Forget ``path`` and what is under it (moved, or a temporary folder removed)."""
    path = os.path.abspath(path)
    _KEPT[:] = [(p, n) for p, n in _KEPT if p != path and not p.startswith(path + os.sep)]


def kept_text(failed: str | None = None) -> str:
    """What was kept, for the message: the notes and the complete files, relative to the failed path's
    folder; the newest :data:`MAX_LISTED` by name, the rest counted."""
    if not _KEPT:
        return "nothing (no output was complete yet)"
    base = os.path.dirname(os.path.abspath(failed)) if failed else os.getcwd()

    def name(p):
        rel = os.path.relpath(p, base)
        return p if rel.startswith("..") else rel

    items = [n or name(p) for p, n in _KEPT]
    notes = [n for _p, n in _KEPT if n]  # the commands' own notes are always listed
    plain = [name(p) for p, n in _KEPT if not n]
    if len(items) > MAX_LISTED:
        shown = plain[-max(1, MAX_LISTED - len(notes)):]
        text = ", ".join(notes + shown)
        return f"{text} and {len(items) - len(notes) - len(shown)} earlier complete file(s)"
    return ", ".join(items)


def is_output_failure(exc: BaseException) -> bool:
    """True for an :class:`OutputError`, and for an OSError whose errno only a write raises (ENOSPC,
    EDQUOT, EROFS, EFBIG): a disk that filled in a writer not ours."""
    return isinstance(exc, OutputError) or (isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS)


def as_output_error(exc: BaseException, path: str | None = None) -> OutputError:
    """``exc`` as an :class:`OutputError` (its own path when it names one)."""
    if isinstance(exc, OutputError):
        return exc
    where = getattr(exc, "filename", None) or path or "(an output)"
    return OutputError(str(where), _reason(exc))


def _remove(path: str) -> None:
    try:
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            os.unlink(path)
    except OSError:
        pass


def reason_in_text(text: str) -> str | None:
    """The write failure a child process reported in ``text`` (its stderr: ffmpeg's "No space left on
    device"), as "No space left on device (errno 28)"; None when it names none of :data:`WRITE_ERRNOS`."""
    for e in sorted(WRITE_ERRNOS):
        if os.strerror(e) in text:
            return f"{os.strerror(e)} (errno {e})"
    if "database or disk is full" in text:  # SQLITE_FULL (an optuna study.db)
        return f"{os.strerror(errno.ENOSPC)} (errno {errno.ENOSPC}; SQLite: database or disk is full)"
    if "attempt to write a readonly database" in text:
        return "SQLite: attempt to write a readonly database"
    return None


def reason_of(exc: BaseException) -> str | None:
    """The write failure behind ``exc`` or its causes (an OSError of :data:`WRITE_ERRNOS`, a child's or
    SQLite's message naming one), as :func:`reason_in_text` says it; None when there is none."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            return _reason(exc)
        why = reason_in_text(str(exc))
        if why is not None:
            return why
        exc = exc.__cause__ or exc.__context__
    return None


@contextlib.contextmanager
def writing(path: str, note: str | None = None, partial: tuple[str, ...] = (), keep_on_error: bool = False,
            record: bool = True):
    """Around a writer of ``path`` (a file or a folder) that is not one of ours: any OSError raised inside
    becomes an :class:`OutputError` naming ``path`` (or the file the error names), ``path`` and ``partial``
    (its temporaries) are removed unless ``keep_on_error``; on success ``path`` is recorded as kept (unless
    not ``record``: a temporary)."""
    try:
        yield
    except OutputError:
        for p in partial:
            _remove(p)
        raise
    except OSError as exc:
        for p in partial + (() if keep_on_error else (path,)):
            _remove(p)
        if not keep_on_error:
            forget(path)
        if getattr(exc, "filename", None) in partial:  # named by the file it was to become
            exc.filename = path
        raise as_output_error(exc, path) from None
    if record:
        kept(path, note)


def makedirs(path: str) -> str:
    """``os.makedirs(path, exist_ok=True)``; a failure is an :class:`OutputError` naming ``path``."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise OutputError(path, _reason(exc)) from None
    return path


def partial_path(path: str) -> str:
    """The temporary name ``path`` is written under (beside it, hidden, the same extension)."""
    head, tail = os.path.split(os.path.abspath(path))
    root, ext = os.path.splitext(tail)
    return os.path.join(head, f".{root}.partial{ext}")  # the extension kept: writers that go by it


def _atomic(path: str, write, note: str | None = None, keep_previous: bool = False) -> str:
    """``write(tmp)`` then rename ``tmp`` → ``path``; on any OSError both removed (``path`` kept if
    ``keep_previous``: a previous version written to stay true), :class:`OutputError`."""
    path = os.path.abspath(path)
    makedirs(os.path.dirname(path))
    tmp = partial_path(path)
    with writing(path, note, partial=(tmp,), keep_on_error=keep_previous):
        write(tmp)
        os.replace(tmp, path)
    return path


def write_text(path: str, text: str, note: str | None = None, keep_previous: bool = False) -> str:
    """``text`` to ``path`` (UTF-8), complete or not at all; returns the absolute path. When it fails the
    file it was to replace is removed too, unless ``keep_previous`` (a version that stays true: run.json's
    first, flagged incomplete)."""
    def w(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
    return _atomic(path, w, note, keep_previous)


def write_json(path: str, obj, note: str | None = None, newline: bool = False, keep_previous: bool = False,
               **dump_kw) -> str:
    """``json.dump(obj, …, **dump_kw)`` to ``path`` (``newline``: a final newline), as :func:`write_text`."""
    return write_text(path, json.dumps(obj, **dump_kw) + ("\n" if newline else ""), note, keep_previous)


def save_figure(fig, path: str, note: str | None = None, **savefig_kw) -> str:
    """A matplotlib figure to ``path`` (format from its extension), complete or not at all."""
    fmt = os.path.splitext(path)[1].lstrip(".") or None
    return _atomic(path, lambda tmp: fig.savefig(tmp, format=fmt, **savefig_kw), note)

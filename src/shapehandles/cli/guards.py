"""Checks every command runs on its output paths before any work, and the stdout guard.

An output must never be one of the command's inputs (compared as resolved paths and, when
both exist, as the same file: symlinks and hard links included), and a file output must
carry the suffix of what the command writes. Commands call these first, so a refusal costs
nothing and touches nothing. :func:`guarded_stdout` makes a lost standard output an error
too. Light imports only: ``cli/main.py`` uses it for every command.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

from shapehandles.errors import ShapeHandlesError


def same_path(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file or folder (resolved paths, or ``os.path.samefile``)."""
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        return os.path.samefile(pa, pb)
    except OSError:  # one of them does not exist (yet)
        return False


def refuse_inputs(output: str | os.PathLike, inputs: Iterable[str | os.PathLike | None]) -> None:
    """Raise when ``output`` is one of ``inputs`` (``None`` entries are skipped)."""
    for src in inputs:
        if src is not None and same_path(output, src):
            raise ShapeHandlesError(f"output {output} is the input {src}: choose another output path")


def output_file(
    output: str | os.PathLike, suffixes: Iterable[str], inputs: Iterable[str | os.PathLike | None] = ()
) -> Path:
    """Check a file output: one of ``suffixes`` (e.g. ``(".json",)``), not a folder, not an input."""
    p = Path(output)
    allowed = tuple(s.lower() for s in suffixes)
    names = allowed[0] if len(allowed) == 1 else f"{', '.join(allowed[:-1])} or {allowed[-1]}"
    if p.suffix.lower() not in allowed:
        raise ShapeHandlesError(f"output {p} must be a {names} file")
    if p.is_dir():
        raise ShapeHandlesError(f"output {p} is a folder; give a file name ending in {names}")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ShapeHandlesError(f"cannot write {p}: {parent} is not a folder")
            break
    refuse_inputs(p, inputs)
    return p


def output_folder(output: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = ()) -> Path:
    """Check a folder output: not an existing file, not an input (its files are checked on writing)."""
    p = Path(output)
    if p.exists() and not p.is_dir():
        raise ShapeHandlesError(f"output {p} is an existing file; the command writes a folder")
    refuse_inputs(p, inputs)
    return p


def refuse_overwriting_inputs(folder: Path, names: Iterable[str], inputs: Iterable[str | os.PathLike | None]) -> None:
    """Raise when writing ``names`` into ``folder`` would replace one of ``inputs``."""
    ins = [i for i in inputs if i is not None]
    for name in names:
        refuse_inputs(folder / name, ins)


class _GuardedStdout:
    """``sys.stdout`` whose write errors (closed at start with ``>&-``, a full disk, a closed pipe)
    become one :class:`ShapeHandlesError` instead of a traceback or silently lost output."""

    def __init__(self, inner) -> None:
        self._inner = inner

    def write(self, text: str) -> int:
        if self._inner is None:
            raise ShapeHandlesError("cannot write the output: standard output is closed")
        try:
            return self._inner.write(text)
        except OSError as e:
            raise self._lost(e) from None

    def flush(self) -> None:
        if self._inner is None:
            return
        try:
            self._inner.flush()
        except OSError as e:
            raise self._lost(e) from None

    def isatty(self) -> bool:
        return self._inner is not None and self._inner.isatty()

    def __getattr__(self, name: str):
        if self._inner is None:
            raise ShapeHandlesError("cannot write the output: standard output is closed")
        return getattr(self._inner, name)

    def _lost(self, e: OSError) -> ShapeHandlesError:
        try:
            fd = self._inner.fileno()
        except (AttributeError, OSError, ValueError):  # not a real file (a test's capture): nothing to quiet
            fd = None
        if fd is not None:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, fd)  # the interpreter's flush at exit must not fail a second time
            os.close(devnull)
        return ShapeHandlesError(f"cannot write the output to standard output: {e.strerror or e}")


@contextlib.contextmanager
def guarded_stdout() -> Iterator[None]:
    """Run a command with :class:`_GuardedStdout` as ``sys.stdout``, flushed (and checked) at the end."""
    inner = sys.stdout
    guarded = _GuardedStdout(inner)
    sys.stdout = guarded
    try:
        yield
        guarded.flush()
    finally:
        sys.stdout = inner

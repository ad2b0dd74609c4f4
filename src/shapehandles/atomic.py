"""Atomic writes: a temporary file (or folder) next to the destination, then one rename.

A reader never sees a half-written result, and a crash leaves the old file intact. The
temporary is created like a plain ``open()`` would create the file (mode ``0o666`` less the
umask, or the mode of the file it replaces), so shared folders stay readable to their group.
Every write error (a full disk, a file-size limit) is one :class:`ShapeHandlesError` naming
the destination.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

from shapehandles.errors import ShapeHandlesError


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (and parents) as a folder, or raise a clear error."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ShapeHandlesError(f"cannot create output folder {p}: {e.strerror or e}") from None
    if not p.is_dir():
        raise ShapeHandlesError(f"output path {p} exists and is not a folder")
    if not os.access(p, os.W_OK):
        raise ShapeHandlesError(f"output folder {p} is not writable")
    return p


def _write_error(dest: Path, e: OSError) -> ShapeHandlesError:
    return ShapeHandlesError(f"cannot write {dest}: {e.strerror or e}")


def _temp_name(dest: Path, kind: str) -> Path:
    """A hidden, unique-looking sibling of ``dest`` that keeps its suffix (writers dispatch on it)."""
    return dest.parent / f".{dest.name}.{secrets.token_hex(4)}.{kind}{dest.suffix}"


def _create_temp_file(dest: Path, claimed: list[Path]) -> Path:
    """Create an empty temporary file beside ``dest`` with the mode ``open(dest, "w")`` would give.

    Its name goes into ``claimed`` before the file is created, so that a stop (Ctrl-C, SIGTERM)
    raised the moment a call returns, before the caller holds the name, still lets the caller
    remove it: Python raises signal handlers' exceptions right after a call, not only inside
    ``try`` blocks.
    """
    for _ in range(100):
        tmp = _temp_name(dest, "tmp")
        claimed.append(tmp)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
        except FileExistsError:
            claimed.pop()  # someone else's file: never removed by us
            continue
        except OSError as e:
            raise _write_error(dest, e) from None
        try:
            with contextlib.suppress(FileNotFoundError):
                os.fchmod(fd, os.stat(dest).st_mode & 0o7777)  # replacing a file keeps its mode
        finally:
            os.close(fd)
        return tmp
    raise ShapeHandlesError(f"cannot write {dest}: no free temporary name beside it")


def _parent_folder(dest: Path) -> Path:
    parent = dest.parent if str(dest.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise ShapeHandlesError(f"cannot write {dest}: {parent} is not a folder")
    if not parent.is_dir():
        ensure_writable_dir(parent)
    return parent


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``.

    The temporary file keeps the destination's suffix so that writers that dispatch on it
    (trimesh, PIL) work. On any error the temporary file is removed and ``path`` is untouched;
    an ``OSError`` inside the block (the block writes the file) names ``path``.
    """
    dest = Path(path)
    _parent_folder(dest)
    claimed: list[Path] = []
    try:
        tmp = _create_temp_file(dest, claimed)
        yield tmp
        os.replace(tmp, dest)
    except BaseException as e:
        for t in claimed:
            with contextlib.suppress(OSError):
                t.unlink()
        if isinstance(e, OSError):
            raise _write_error(dest, e) from None
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Atomically write ``data`` to ``path`` (fsynced before the rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write UTF-8 ``text`` to ``path``."""
    write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty staging folder; on success its files become ``path``'s, all or none.

    A new ``path`` is the staging folder renamed (one step, the folder created like
    ``mkdir`` would). Into an existing folder the finished files move with one rename each
    (no data is written then, so a full disk cannot stop it half-way), replacing files of the
    same names and leaving the others. On any error the staging folder is removed and
    ``path`` is untouched. The staging folder is a hidden sibling of a new ``path``, or a
    hidden folder inside an existing one (same file system, so the renames are atomic).
    """
    dest = Path(path)
    if dest.exists() and not dest.is_dir():
        raise ShapeHandlesError(f"output path {dest} exists and is not a folder")
    merge = dest.is_dir()
    if merge:
        ensure_writable_dir(dest)
        stage = dest / f".{secrets.token_hex(4)}.staging"
    else:
        _parent_folder(dest)
        stage = _temp_name(dest, "staging")
    ours = True  # False once the name turns out to be someone else's folder
    try:
        try:  # inside the clean-up's try: a stop raised as mkdir returns still removes the folder
            os.mkdir(stage, 0o777)  # the umask applies, as for a plain mkdir
        except OSError as e:
            ours = not isinstance(e, FileExistsError)
            raise _write_error(dest, e) from None
        yield stage
        if merge or not _rename_new(stage, dest):
            for f in sorted(stage.iterdir()):
                os.replace(f, dest / f.name)
            stage.rmdir()
    except BaseException as e:
        if ours:
            shutil.rmtree(stage, ignore_errors=True)
        if isinstance(e, OSError):
            raise _write_error(dest, e) from None
        if isinstance(e, ShapeHandlesError):  # name the file as the user will look for it
            raise ShapeHandlesError(str(e).replace(str(stage), str(dest))) from None
        raise


def _rename_new(stage: Path, dest: Path) -> bool:
    """Rename ``stage`` to ``dest``; False when ``dest`` appeared meanwhile (then merge into it)."""
    try:
        os.rename(stage, dest)
    except OSError:
        if dest.is_dir():
            return False
        raise
    return True

"""Atomic file output: write to a temporary file beside the target, then rename.

A reader never sees a half-written file, and a crash leaves the previous file
(if any) intact.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
import time
from pathlib import Path
from typing import IO, Callable, Iterator

from usm_dyn.errors import UsmError

#: A temporary file of ours older than this is left over from a killed writer [s].
STALE_AFTER_S = 600.0


def check_output_path(path, what: str = "output file") -> Path:
    """``path`` as a Path that a file can be written to, or a UsmError saying why not.

    Refused: an empty path, an existing folder, and anything existing that is
    not a regular file (a symlink or a device node would be replaced by a
    plain file), and a place where nothing can be written (the parent folder
    is probed with a real write; folders created for the probe are removed
    again, the writer creates them). Call it before a long computation, so
    that a bad target fails first, not after the work, and a failed run
    leaves no empty folder behind.
    """
    path = _replaceable(path, what)
    _probe_folder(path.parent, what, path, keep=False)
    return path


def _replaceable(path, what: str) -> Path:
    """``path`` as a Path, unless it is empty, a folder, a link or another non-regular file."""
    if path is None or (isinstance(path, str) and path.strip() == ""):
        raise UsmError(f"{what}: expected a file path, got {path!r}")
    if not isinstance(path, (str, os.PathLike)):
        raise UsmError(f"{what}: expected a file path, got {type(path).__name__}")
    path = Path(path)
    if path.is_symlink():
        raise UsmError(f"{what} {path} is a symbolic link; refusing to replace it with a file")
    if path.exists():
        if path.is_dir():
            raise UsmError(f"{what} {path} is a folder; give a file name")
        if not path.is_file():
            raise UsmError(f"{what} {path} exists and is not a regular file; refusing to replace it")
    return path


def check_output_dir(path, what: str = "output folder", keep: bool = True) -> Path:
    """``path`` as a Path of a folder that files can be written into, or a
    UsmError: an empty path, an existing file, a place where nothing can be
    written. The folder is created if missing; with ``keep=False`` the folders
    created for the check are removed again (a check before a run that may
    fail; the writers create them)."""
    if path is None or (isinstance(path, str) and path.strip() == ""):
        raise UsmError(f"{what}: expected a folder, got {path!r}")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsmError(f"{what} {path} exists and is not a folder")
    _probe_folder(path, what, path, keep)
    return path


def _probe_folder(folder: Path, what: str, path: Path, keep: bool = True) -> None:
    """Create ``folder`` if missing and write a probe file in it, or a UsmError;
    unless ``keep``, remove the folders it created.

    A real write, because permission bits do not tell (root may write where
    nothing can be created, as in /proc)."""
    created = [p for p in (folder, *folder.parents) if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".usm-dyn-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UsmError(f"{what} {path}: cannot write in {folder}: {exc.strerror or exc}") from exc
    finally:
        if not keep:
            for p in created:  # deepest first; a folder another process filled meanwhile stays
                with contextlib.suppress(OSError):
                    p.rmdir()


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temporary files of our pattern for ``path`` that a killed writer left."""
    now = time.time()
    for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        with contextlib.suppress(OSError):
            if stale.is_file() and not stale.is_symlink() and now - stale.stat().st_mtime > STALE_AFTER_S:
                stale.unlink()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    Args:
        path: Final file path. Its parent folder is created if missing. It must
            not be a folder, a symlink or another non-regular file
            (:func:`check_output_path`).
    """
    path = _replaceable(path, "output file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise UsmError(f"cannot write {path}: {exc}") from exc
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the file the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        _replaceable(path, "output file")  # it may have become a folder or a link meanwhile
        try:
            os.replace(tmp_path, path)
        except OSError as exc:
            raise UsmError(f"cannot write {path}: {exc.strerror or exc}") from exc
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write a file atomically through ``write(fileobj)``; return its path.

    ``numpy.savez`` and ``Figure.savefig`` both accept the binary file object.
    """
    with atomic_path(path) as tmp:
        try:
            with open(tmp, "wb") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:  # a full disk, say: name the user's file, not the temporary one
            raise UsmError(f"cannot write {path}: {exc.strerror or exc}") from exc
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_atomic(path, lambda fh: fh.write(text.encode()))

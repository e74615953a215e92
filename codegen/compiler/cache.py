"""The codegen cache: one folder per key, built once under a lock, checked before it is trusted.

An entry holds the generated sources, ``manifest.json``, the compiled
``libusm.so`` and ``checksums.json``. It is built into a temporary folder
that is renamed into place, under an exclusive ``flock`` per key, so that
processes that need one entry at once compile it once, and an interrupted
build never leaves a partial entry. An entry whose checksums do not match is
moved aside and rebuilt. The cache is bounded (:func:`max_cache_bytes`,
``$USM_DYN_CACHE_SIZE``): after each build the least recently loaded entries
are removed beyond it (:func:`trim`); ``usm cache list|size|clear`` shows and
empties it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from usm_dyn.codegen.compiler.toolchain import compiler
from usm_dyn.errors import CodegenError
from usm_dyn.storage import write_text_atomic

#: Flags every generated file must compile with (embedded C99, libm only: ``codegen/README.md``).
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")


#: The optimisation levels ``$USM_DYN_OPT`` may choose.
OPT_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os")


def cflags(group: str) -> tuple[str, ...]:
    """The compiler flags of a function group's library (:data:`CFLAGS`; -O1 for
    ``derivatives`` and every loop's Jacobian, see above). ``$USM_DYN_OPT``
    (one of :data:`OPT_LEVELS`) sets the level of every group instead: the
    test suite builds at -O1, which compiles in about half the time of -O2
    (the thesis's model: 9 s against 16 s) for code about as fast. The flags
    are part of the cache key, so each level has its own entries."""
    level = os.environ.get("USM_DYN_OPT", "")
    if level and level not in OPT_LEVELS:
        raise CodegenError(f"USM_DYN_OPT: expected one of {list(OPT_LEVELS)}, got {level!r}")
    if not level:
        level = "-O1" if group == "derivatives" or group.endswith("_loop_jacobian") else "-O2"
    return tuple(level if f == "-O2" else f for f in CFLAGS)


def compile_shared(src: Path, lib: Path, flags: tuple[str, ...] = CFLAGS, libraries: tuple[str, ...] = ()) -> None:
    """Compile ``src`` into the shared library ``lib`` with ``flags`` (default :data:`CFLAGS`),
    linked with the static ``libraries`` (paths) and libm."""
    cmd = compiler() + list(flags) + ["-fPIC", "-shared", str(src), "-o", str(lib), *libraries, "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CodegenError(f"compiling {src} failed: {exc}") from exc
    if proc.returncode != 0:
        raise CodegenError(f"compiling {src} failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")


@dataclass(frozen=True)
class BuiltLibrary:
    """A generated and compiled library in the cache."""

    path: Path  # the shared object
    manifest: dict
    built: bool = False  # whether this call generated and compiled it (False: found in the cache)


#: The cache's folder of build locks, one file per entry (:func:`_entry_lock`).
LOCKS = ".locks"


#: The file of a cache entry that records the SHA-256 of its manifest and library.
CHECKSUMS = "checksums.json"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def valid_entry(entry: Path, key: str) -> dict | None:
    """The manifest of a complete, unaltered cache entry, else None.

    An entry is trusted only if its checksums file matches the manifest and the
    library byte for byte: a truncated library would crash the process when
    loaded (SIGBUS), and altered work sizes in the manifest would make the
    binding's buffers too small.
    """
    try:
        sums = json.loads((entry / CHECKSUMS).read_text())
        manifest_text = (entry / "manifest.json").read_text()
        manifest_sum = hashlib.sha256(manifest_text.encode()).hexdigest()
        if (
            not isinstance(sums, dict)
            or sums.get("manifest.json") != manifest_sum
            or sums.get("libusm.so") != _sha256(entry / "libusm.so")
        ):
            return None
        manifest = json.loads(manifest_text)
    except (OSError, ValueError):
        return None
    if (
        not isinstance(manifest, dict)
        or manifest.get("cache_key") != key
        or not isinstance(manifest.get("functions"), list)
    ):
        return None
    return manifest


def _build_entry(root: Path, key: str, build_into: Callable[[Path], None]) -> None:
    """``build_into`` a temporary folder, checksum it, then rename it to the entry."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=root))
    except OSError as exc:
        raise CodegenError(f"cannot write the codegen cache {root}: {exc}") from exc
    try:
        build_into(tmp)
        write_text_atomic(
            tmp / CHECKSUMS,
            json.dumps(
                {"manifest.json": _sha256(tmp / "manifest.json"), "libusm.so": _sha256(tmp / "libusm.so")}, indent=2
            )
            + "\n",
        )
        try:
            os.rename(tmp, root / key)
        except OSError:  # another process finished first; its entry is checked by the caller
            if not (root / key).exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: The cache's default bound [bytes] (``$USM_DYN_CACHE_SIZE`` sets another):
#: some hundreds of entries (one of the thesis's variant takes 1 to 3 MB).
DEFAULT_MAX_BYTES = 1024**3

_UNITS = {"": 1, "B": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


def parse_size(text) -> int:
    """A size like ``500M``, ``2G``, ``1.5G`` or ``1000000`` as bytes (binary units), or a CodegenError."""
    value = str(text).strip().upper().removesuffix("IB").removesuffix("B")
    unit = value[-1:] if value[-1:] in _UNITS else ""
    try:
        n = float(value[: len(value) - len(unit)]) * _UNITS[unit]
    except ValueError:
        n = float("nan")
    if not (n >= 0 and n < 2**63):
        raise CodegenError(f"cache size: expected a number of bytes >= 0 with an optional K, M, G or T, got {text!r}")
    return int(n)


def max_cache_bytes() -> int:
    """The cache's bound [bytes]: ``$USM_DYN_CACHE_SIZE`` (:func:`parse_size`), else :data:`DEFAULT_MAX_BYTES`."""
    text = os.environ.get("USM_DYN_CACHE_SIZE", "").strip()
    return parse_size(text) if text else DEFAULT_MAX_BYTES


@dataclass(frozen=True)
class CacheEntry:
    """One entry of the cache, as ``usm cache list`` shows it."""

    key: str
    path: Path
    group: str  # the function group (``model``, ``aidc_loop``, ...)
    variant: str
    size_bytes: int
    last_used: float  # when a process last loaded it [s since the epoch]


def _folder_bytes(folder: Path) -> int:
    total = 0
    for dirpath, _, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(dirpath, name)).st_size
    return total


def entries(root: Path) -> list[CacheEntry]:
    """The cache's complete entries, least recently used first (a folder being
    built, the binding's own extension and the locks are not entries)."""
    out = []
    if not Path(root).is_dir():
        return out
    for folder in Path(root).iterdir():
        if folder.name.startswith(".") or not (folder / CHECKSUMS).is_file():
            continue
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
            used = folder.stat().st_mtime
        except (OSError, ValueError):
            continue
        if not isinstance(manifest, dict):
            continue
        out.append(
            CacheEntry(
                folder.name,
                folder,
                str(manifest.get("group", "?")),
                str(manifest.get("variant", "?")),
                _folder_bytes(folder),
                used,
            )
        )
    return sorted(out, key=lambda e: (e.last_used, e.key))


def remove_entry(root: Path, entry: CacheEntry) -> None:
    """Remove ``entry`` under its build lock: renamed aside atomically, then deleted.
    A process that has it loaded keeps its mapping (the file is unlinked, not
    overwritten); one that needs it again rebuilds it."""
    with _entry_lock(root, entry.key):
        aside = Path(root) / f".{entry.key}.removed.{os.getpid()}"
        try:
            os.rename(entry.path, aside)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise CodegenError(f"cannot remove the cache entry {entry.path}: {exc.strerror or exc}") from exc
        shutil.rmtree(aside, ignore_errors=True)
    with contextlib.suppress(OSError):
        (Path(root) / LOCKS / entry.key).unlink()


def trim(root: Path, max_bytes: int, keep: tuple[str, ...] = ()) -> list[CacheEntry]:
    """Remove the least recently used entries until the cache holds at most
    ``max_bytes`` [bytes]; the entries in ``keep`` stay. Returns the removed."""
    current = entries(root)
    total = sum(e.size_bytes for e in current)
    removed = []
    for entry in current:
        if total <= max_bytes:
            break
        if entry.key in keep:
            continue
        remove_entry(root, entry)
        total -= entry.size_bytes
        removed.append(entry)
    return removed


def ensure_library(root: Path, key: str, build_into: Callable[[Path], None]) -> BuiltLibrary:
    """The entry ``key`` of the cache ``root``, made on a miss by ``build_into(folder)``, which
    writes ``manifest.json`` and compiles ``libusm.so`` into the (temporary) folder it is given.

    A miss takes the entry's lock (:func:`_entry_lock`), so that processes
    that need the same entry at once (Dask workers, parallel studies) compile
    it once: the first builds, the others wait and then find it. The build
    happens in a temporary folder that is renamed into place, so an
    interrupted build never leaves a partial entry. An entry that is
    incomplete or altered (its checksums do not match) is moved aside and
    rebuilt.
    """
    entry = root / key
    manifest = valid_entry(entry, key) if entry.exists() else None
    if manifest is not None:  # the usual case: no lock needed to read a finished entry
        with contextlib.suppress(OSError):  # its use, for the least-recently-used bound (:func:`trim`)
            os.utime(entry)
        return BuiltLibrary(entry / "libusm.so", manifest)
    compiler()  # fail early, before anything is written to the cache
    with _entry_lock(root, key):
        if entry.exists():
            manifest = valid_entry(entry, key)
            if manifest is not None:  # another process built it while this one waited
                return BuiltLibrary(entry / "libusm.so", manifest)
            # Corrupt: move it out of the way atomically, then build a fresh one.
            aside = root / f".{key}.corrupt.{os.getpid()}"
            try:
                os.rename(entry, aside)
            except OSError:
                pass
            shutil.rmtree(aside, ignore_errors=True)
        _build_entry(root, key, build_into)
        manifest = valid_entry(entry, key)
    if manifest is None:
        raise CodegenError(f"codegen cache entry {entry} is still incomplete after a rebuild")
    trim(root, max_cache_bytes(), keep=(key,))
    return BuiltLibrary(entry / "libusm.so", manifest, built=True)


@contextlib.contextmanager
def _entry_lock(root: Path, key: str):
    """An exclusive lock on building the cache entry ``key``, across processes
    (``flock`` on ``<root>/.locks/<key>``; released when the process exits,
    however it exits)."""
    try:
        (root / LOCKS).mkdir(parents=True, exist_ok=True)
        handle = open(root / LOCKS / key, "a+")
    except OSError as exc:
        raise CodegenError(f"cannot write the codegen cache {root}: {exc}") from exc
    with handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)

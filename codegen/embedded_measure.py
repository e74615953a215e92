"""What a generated controller step costs on its target: stack (``-fstack-usage``) and code size.

The stack of a function is its own frame plus the deepest chain of the
frames of what it calls, read from GCC's call graph
(``-fcallgraph-info=su``, one ``.ci`` file per source). A call cycle is
reported as an error, since the generated code promises no recursion; the
one exception is DAQP's pivoting, which recurses at most once per active
constraint, and is counted to that depth. Calls into the C
library (``memcpy``, ``sqrt``, ...) have no frame in the graph; they are
listed beside the number.

Targets: ``cortex-m7`` (``arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16
-mfloat-abi=hard``, Debian's ``gcc-arm-none-eabi``) where it is installed,
else ``host`` (the C compiler of the compiled backend).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from usm_dyn.codegen.compiler.toolchain import compiler
from usm_dyn.errors import CodegenError

#: The flags a generated step is meant to be built with (its manifest lists them; the tests and the example use them).
RECOMMENDED_CFLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-Wall", "-Wextra", "-Werror", "-pedantic")

#: Flags of each target, before :data:`RECOMMENDED_CFLAGS`.
TARGETS = {
    "cortex-m7": ("arm-none-eabi-gcc", ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb")),
    "host": (None, ()),
}

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \((static|dynamic|dynamic,bounded)\)")


def available_target() -> str:
    """``cortex-m7`` where ``arm-none-eabi-gcc`` is installed, else ``host``."""
    return "cortex-m7" if shutil.which(TARGETS["cortex-m7"][0]) else "host"


def target_compiler(target: str) -> list[str]:
    """The compiler command of ``target`` and its flags."""
    if target not in TARGETS:
        raise CodegenError(f"target: expected one of {list(TARGETS)}, got {target!r}")
    cc, flags = TARGETS[target]
    if cc is None:
        return [*compiler(), *flags]
    if shutil.which(cc) is None:
        raise CodegenError(f"{cc} not found: install Debian's gcc-arm-none-eabi (make embedded-tools)")
    return [cc, *flags]


def _compile_flags(build: dict) -> list[str]:
    return [*RECOMMENDED_CFLAGS, *(f"-I{d}" for d in build["include_dirs"]), *(f"-D{d}" for d in build["defines"])]


def call_graph(folder: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """``(frames, calls)`` from the ``.ci`` files in ``folder``: each function's
    own frame [bytes] and the functions it calls."""
    frames, calls = {}, {}
    for ci in folder.glob("*.ci"):
        text = ci.read_text()
        for title, label in _NODE.findall(text):
            m = _BYTES.search(label)
            if m is not None:
                if m.group(2) == "dynamic":
                    raise CodegenError(f"{title}: a frame of dynamic size (a variable-length array or alloca)")
                frames[title] = max(frames.get(title, 0), int(m.group(1)))
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls


def deepest(
    function: str, frames: dict[str, int], calls: dict[str, set[str]], recursion: tuple[str, int] | None = None
) -> tuple[int, set[str]]:
    """The stack of ``function`` [bytes] and the library functions it reaches (no frame known).

    Args:
        recursion: ``(prefix, depth)``: functions whose name starts with
            ``prefix`` may recur, each at most ``depth`` times on a chain (a
            bound the caller knows; DAQP's pivoting recurses at most once per
            active constraint). Any other cycle is an error.
    """
    external: set[str] = set()
    memo: dict[tuple, int] = {}

    def may_recur(f: str) -> bool:
        return recursion is not None and f.rpartition(":")[2].startswith(recursion[0])

    def visit(f: str, path: tuple[str, ...]) -> int:
        seen = path.count(f)
        if seen and not may_recur(f):
            raise CodegenError(f"recursion in the generated step: {' -> '.join(path + (f,))}")
        if seen and seen >= recursion[1]:  # may_recur: recursion is given
            return 0  # the bound on the depth of the recursion
        if f not in frames:
            external.add(f)
            return 0
        key = (f, tuple(sorted((g, path.count(g)) for g in set(path) if may_recur(g))))
        if key not in memo:
            below = max((visit(g, path + (f,)) for g in calls.get(f, ())), default=0)
            memo[key] = frames[f] + below
        return memo[key]

    return visit(function, ()), external


def compile_objects(folder: Path, build: dict, target: str, out: Path, extra=()) -> list[Path]:
    """Compile the step's sources in ``folder`` into objects in ``out`` for ``target``."""
    cc = target_compiler(target)
    objects = []
    for i, src in enumerate(build["c_sources"]):
        obj = out / f"{i:02d}_{Path(src).stem}.o"
        cmd = [*cc, *_compile_flags(build), *extra, "-c", src, "-o", str(obj)]
        done = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
        if done.returncode != 0:
            raise CodegenError(f"{' '.join(cmd[:1])} failed on {src}: {done.stderr.strip()[-2000:]}")
        objects.append(obj)
    return objects


def stack_usage(
    folder, name: str, build: dict, target: str | None = None, recursion: tuple[str, int] | None = None
) -> dict[str, int]:
    """``{target: bytes}``: the stack the step ``name`` in ``folder`` needs on ``target``
    (default :func:`available_target`), its frames and its callees' (``recursion``: :func:`deepest`)."""
    target = target or available_target()
    with tempfile.TemporaryDirectory() as tmp:
        compile_objects(Path(folder), build, target, Path(tmp), ("-fstack-usage", "-fcallgraph-info=su"))
        frames, calls = call_graph(Path(tmp))
    if name not in frames:
        raise CodegenError(f"{name} is not in the call graph of its sources")
    total, _ = deepest(name, frames, calls, recursion)
    return {target: total}

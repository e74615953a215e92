"""Where the generated code is built: the C compiler and the cache folder.

Shared by the library build (:mod:`usm_dyn.codegen.build`) and the binding's
extension (:mod:`usm_dyn.codegen.compiler.binding`).
"""

from __future__ import annotations

import os
import shlex
import shutil
from pathlib import Path

from usm_dyn.errors import CodegenError


def compiler() -> list[str]:
    """The C compiler command (``$CC``, default ``cc``), or a CodegenError saying how to get one."""
    cmd = shlex.split(os.environ.get("CC", "cc"))
    if not cmd or shutil.which(cmd[0]) is None:
        raise CodegenError(
            f"the compiled backend needs a C compiler, and {cmd[0] if cmd else '$CC'!r} was not found: "
            "install one (Debian/Ubuntu: `apt-get install gcc`), or set CC, or use backend='numpy'"
        )
    return cmd


def cache_root() -> Path:
    """Where compiled libraries are kept (see the module docstring)."""
    if os.environ.get("USM_DYN_CACHE"):
        return Path(os.environ["USM_DYN_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "usm-dyn"

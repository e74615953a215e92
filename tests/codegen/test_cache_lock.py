"""Concurrent first builds of one codegen cache entry: compiled once, loaded by all."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_BUILD = """
import hashlib, json, sys
import usm_dyn
from usm_dyn.codegen.build import ensure_built
usm = usm_dyn.from_chain(("LSL", "yz"))
built = ensure_built(usm, sys.argv[1], "model")
sha = hashlib.sha256(built.path.read_bytes()).hexdigest()
print(json.dumps({"built": built.built, "path": str(built.path), "sha": sha}))
"""


def test_two_processes_building_one_entry_compile_it_once_and_load_the_same_library(tmp_path):
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _BUILD, str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outs]
    results = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
    assert sorted(r["built"] for r in results) == [False, True]  # one compiled, the other waited and found it
    assert results[0]["path"] == results[1]["path"] and results[0]["sha"] == results[1]["sha"]
    # Nothing half-built is left beside the entry: only the entry, the binding's extension and the locks.
    names = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("fastcall-"))
    assert names == [".locks", Path(results[0]["path"]).parent.name]

"""The codegen cache's bound: least recently used entries go first, and ``usm cache``.

The entries here are built by :func:`ensure_library` with a stand-in build (a
manifest and a library file of a known size), so that the bound's arithmetic
is checked against sizes this test chose, without compiling anything.
"""

from __future__ import annotations

import json
import os
import time

import pytest

from usm_dyn.cli import main
from usm_dyn.codegen.compiler.cache import (
    ensure_library,
    entries,
    parse_size,
    trim,
)
from usm_dyn.errors import CodegenError

KIB = 1024


def _build(size: int, group: str = "model"):
    def build_into(folder):
        (folder / "libusm.so").write_bytes(b"\0" * size)
        key = folder.name.split(".")[1]  # the temporary folder is .<key>.<random>
        manifest = {"cache_key": key, "functions": [], "group": group, "variant": "thesis"}
        (folder / "manifest.json").write_text(json.dumps(manifest))

    return build_into


def _age(root, key: str, seconds_ago: float):
    t = time.time() - seconds_ago
    os.utime(root / key, (t, t))


@pytest.mark.parametrize(
    "text, expected",
    [("1000", 1000), ("500K", 500 * KIB), ("2G", 2 * KIB**3), ("1.5M", int(1.5 * KIB**2)), ("3 MiB", 3 * KIB**2)],
)
def test_sizes_are_read_in_binary_units(text, expected):
    assert parse_size(text) == expected


@pytest.mark.parametrize("text", ["", "-1", "lots", "1X", "1e30"])
def test_a_bad_size_is_refused(text):
    with pytest.raises(CodegenError, match="cache size: expected a number of bytes"):
        parse_size(text)


def test_the_least_recently_used_entries_go_first_and_a_hit_counts_as_a_use(tmp_path, monkeypatch):
    monkeypatch.setenv("USM_DYN_CACHE_SIZE", "1G")
    for i, key in enumerate(["a" * 20, "b" * 20, "c" * 20]):
        ensure_library(tmp_path, key, _build(100 * KIB))
        _age(tmp_path, key, 300 - 100 * i)  # a oldest, c newest
    ensure_library(tmp_path, "a" * 20, _build(100 * KIB))  # a hit: a is now the newest
    assert [e.key[0] for e in entries(tmp_path)] == ["b", "c", "a"]
    total = sum(e.size_bytes for e in entries(tmp_path))
    assert 300 * KIB < total < 301 * KIB  # the libraries and their small manifests and checksums
    removed = trim(tmp_path, 250 * KIB, keep=("b" * 20,))  # b is kept although it is the oldest
    assert [e.key[0] for e in removed] == ["c"]
    assert sorted(e.key[0] for e in entries(tmp_path)) == ["a", "b"]


def test_a_build_beyond_the_bound_evicts_the_oldest_and_keeps_itself(tmp_path, monkeypatch):
    monkeypatch.setenv("USM_DYN_CACHE_SIZE", "250K")
    ensure_library(tmp_path, "a" * 20, _build(100 * KIB))
    _age(tmp_path, "a" * 20, 100)
    ensure_library(tmp_path, "b" * 20, _build(100 * KIB))
    assert len(entries(tmp_path)) == 2
    built = ensure_library(tmp_path, "c" * 20, _build(100 * KIB))
    assert built.built and built.path.is_file()
    assert sorted(e.key[0] for e in entries(tmp_path)) == ["b", "c"]
    # an entry larger than the bound by itself is kept: it was just asked for
    ensure_library(tmp_path, "d" * 20, _build(400 * KIB))
    assert [e.key[0] for e in entries(tmp_path)] == ["d"]


def test_usm_cache_lists_sizes_and_clears(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("USM_DYN_CACHE", str(tmp_path))
    monkeypatch.setenv("USM_DYN_CACHE_SIZE", "1G")
    ensure_library(tmp_path, "a" * 20, _build(100 * KIB, "aidc_loop"))
    ensure_library(tmp_path, "b" * 20, _build(50 * KIB))
    (tmp_path / "not-an-entry").mkdir()  # the binding's extension, say: not touched
    assert main(["cache", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("a" * 20) and "aidc_loop" in out[0] and "KiB" in out[0]
    assert out[-1].startswith("2 entries, 150.")
    assert main(["cache", "size"]) == 0
    assert "in 2 entries" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0
    assert "removed 2 entries" in capsys.readouterr().out
    assert entries(tmp_path) == [] and (tmp_path / "not-an-entry").is_dir()

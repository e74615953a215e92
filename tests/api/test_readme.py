"""The documentation's commands and Python snippets run as written, shortened where they would take long.

The documentation is the README and the site's written pages (:data:`DOCUMENTS`: getting
started, concepts and the guide; the studies' commands regenerate them and take hours).
Every ``usm ...`` line of a ``sh`` block runs through :func:`usm_dyn.cli.main` in a
fresh folder, with ``--t-final`` cut to :data:`T_SHORT` and sweeps cut to two serial
samples (a model-error sweep on numpy, which compiles nothing per draw), and
a line commented ``# diverges`` must stop with the divergence message; the
Python blocks of the README run in order in one namespace (the README builds on its
earlier blocks), and each page's blocks in order in a copy of it (a page continues the
README's tour), their horizons and sample counts cut the same way. A command a
reader cannot copy (a server that runs until Ctrl-C, a cluster on other machines)
is listed in :data:`NOT_RUN` with the reason.
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

import pytest

from usm_dyn.cli import main

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
#: The documentation whose commands and snippets are run: the README first.
DOCUMENTS = (
    README,
    ROOT / "docs" / "getting-started.md",
    ROOT / "docs" / "concepts.md",
    *sorted((ROOT / "docs" / "guide").glob("*.md")),
)
#: The simulated time a documented command runs for here [s].
T_SHORT = 0.3
#: Commands not run, by a piece of their text, with the reason.
NOT_RUN = {
    "usm view run.npz  ": "serves the replay until Ctrl-C",
    "--view": "serves the live view until Ctrl-C",
    "--scheduler tcp://HOST": "needs a Dask cluster on other machines",
    "make ": "the Makefile's targets are what CI runs",
    "dask ": "starts a Dask cluster on other machines",
    "--controller-on qemu": "builds the step for the Cortex-M7 and runs it under QEMU; the same run is tested (with "
    "the same code, on a small chain) in tests/codegen/test_sil.py",
    "usm report thesis-valve": "its nine runs and the force-gain rule take minutes even when short; each run is tested "
    "in tests/experiments/test_valve.py, the report's writing by the thesis-motion report here",
}


def _where(path: Path, line_no: int) -> str:
    return f"{path.relative_to(ROOT)}:{line_no}"


def _blocks(language: str, path: Path = README) -> list[tuple[int, str]]:
    """``(line, text)`` of the fenced blocks of ``path`` in ``language``."""
    out, lines, start = [], path.read_text().splitlines(), None
    for i, line in enumerate(lines, 1):
        if line.startswith("```"):
            if start is None and line[3:].strip() == language:
                start = i
            elif start is not None:
                out.append((start, "\n".join(lines[start : i - 1])))
                start = None
    return out


def _commands() -> list[tuple[str, str]]:
    """``(where, command)`` of every shell line of the documentation, continuations joined."""
    out = []
    for path in DOCUMENTS:
        for line_no, text in _blocks("sh", path):
            for command in text.replace("\\\n", " ").splitlines():
                command = command.strip()
                if command and not command.startswith("#"):
                    out.append((_where(path, line_no), command))
    return out


def _shortened(argv: list[str]) -> list[str]:
    """``argv`` with a short horizon, and a sweep of two samples in this process."""
    argv = list(argv)
    if argv[0] in ("simulate", "sweep", "report"):
        if "--t-final" in argv:
            argv[argv.index("--t-final") + 1] = str(T_SHORT)
        else:
            argv += ["--t-final", str(T_SHORT)]
    if argv[0] == "sweep":
        if "--samples" in argv:
            argv[argv.index("--samples") + 1] = "2"
        argv.append("--serial")
    if argv[0] == "sweep" and any("model_error" in a for a in argv) and "--backend" in argv:
        # each model-error draw compiles its own library on the compiled backend (about 10 s each)
        argv[argv.index("--backend") + 1] = "numpy"
    if argv[0] == "report" and "--jobs" in argv:
        argv[argv.index("--jobs") + 1] = "1"
    if argv[0] == "view" and "--at" in argv:  # within the short run viewed
        argv[argv.index("--at") + 1] = str(T_SHORT)
    return argv


COMMANDS = _commands()


def test_the_documentation_has_commands_and_every_one_is_run_or_excused():
    assert len(COMMANDS) >= 20
    for where, command in COMMANDS:
        assert command.startswith(("usm ", "make ", "dask ", "DASK_")), f"{where}: {command}"


def _param(where: str, command: str):
    """One documented command; those that run the compiled sampled loop share one worker, so that
    its library (the same for each) is built once rather than waited for by the other worker."""
    sampled = "--control-rate" in command and "--backend compiled" in command
    marks = [pytest.mark.xdist_group("documented-sampled-loop")] if sampled else []
    return pytest.param(where, command, marks=marks, id=f"{where}:{command.split('#')[0].strip()[:60]}")


@pytest.mark.parametrize("where, command", [_param(w, c) for w, c in COMMANDS])
def test_a_documented_command_runs(where, command, tmp_path, monkeypatch, capsys):
    reason = next((why for piece, why in NOT_RUN.items() if piece in command + "  "), None)
    if reason is not None:
        pytest.skip(f"not run here: {reason}")
    argv = shlex.split(command, comments=True)
    assert argv[0] == "usm", f"{where}: {command}"
    if "--screenshot" in argv and not os.environ.get("USM_DYN_CHROMIUM", "1"):
        pytest.skip("no Chromium")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    if argv[1] == "cache":  # not the suite's shared cache, which the other tests are using
        monkeypatch.setenv("USM_DYN_CACHE", str(tmp_path / "cache"))
    if argv[1] == "view":  # the replay of the run the page saved before it
        assert main(["simulate", "passive", "--t-final", str(T_SHORT), "--save", "run.npz", "--quiet"]) == 0
    code = main(_shortened(argv[1:]))
    if "# diverges" in command:  # a documented failure: the page shows its message
        err = capsys.readouterr().err
        assert code == 2 and "the closed loop diverged at t = " in err, f"{where}: `{command}` exited with {code}"
    else:
        assert code == 0, f"{where}: `{command}` exited with {code}"


def _shortened_python(code: str) -> str:
    code = re.sub(r"t_final=[0-9.]+", f"t_final={T_SHORT}", code)
    return re.sub(r"samples=[0-9]+", "samples=2", code)


def test_the_documented_python_blocks_run_in_order(tmp_path, monkeypatch):
    """The README's blocks, in order, in one namespace; then each page's, in order, in a copy of
    it. The sweep blocks' ``LocalEngine(2)`` runs as the serial engine here: a Dask cluster
    costs seconds to start, the guide starts three, and the engines give the same table
    (tests/experiments/test_sweep.py)."""
    from usm_dyn.experiments import sweep
    from usm_dyn.experiments.sweep.engines import LocalEngine, SerialEngine

    class Serial(SerialEngine):
        def __init__(self, workers: int | None = None):
            LocalEngine(workers)  # the guide's arguments are LocalEngine's (it starts nothing until used)
            super().__init__()

    monkeypatch.setattr(sweep, "LocalEngine", Serial)
    monkeypatch.chdir(tmp_path)
    tour = {"__name__": "__main__"}
    ran = 0
    for path in DOCUMENTS:
        namespace = tour if path == README else dict(tour)
        for line_no, code in _blocks("python", path):
            if "dask_jobqueue" in code:  # a SLURM cluster: not on this machine
                continue
            where = _where(path, line_no)
            try:
                exec(compile(_shortened_python(code), where, "exec"), namespace)
            except Exception as exc:  # noqa: BLE001 - the block's place is the message
                pytest.fail(f"{where}: {type(exc).__name__}: {exc}")
            ran += 1
    assert ran >= 6
    assert (tmp_path / "run.npz").is_file() and (tmp_path / "sweeps" / "kd" / "results.parquet").is_file()


#: A repository file or folder written as code in the documentation: ``usm_dyn/plant/grasp.py``, ``codegen/``.
_CITED_PATH = re.compile(r"`((?:usm_dyn|controllers|codegen|tests|benchmarks|docs|urdf)/[\w./-]*)`")
#: ``Name`` ... ``in path.py``: a name the documentation says a module defines.
_CITED_NAME = re.compile(r"`(\w+)`[^`]{0,60}?\s+in\s+`((?:usm_dyn|controllers|codegen)/[\w/]+\.py)`")


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_cited_path_exists_and_defines_the_names_said_to_be_in_it(path):
    """The README's contributing answers (and the guide's) point at real files and names: moving
    a module without updating the sentence that says where it is fails here."""
    text = path.read_text()
    missing = [p for p in _CITED_PATH.findall(text) if not (ROOT / p).exists() and "*" not in p]
    assert not missing, f"{path.name} cites paths that do not exist: {missing}"
    undefined = [
        (name, module)
        for name, module in _CITED_NAME.findall(text)
        if not re.search(rf"^(?:class |def |){name}\b", (ROOT / module).read_text(), re.MULTILINE)
        and not re.search(rf"^\s+(?:def )?{name}\b", (ROOT / module).read_text(), re.MULTILINE)
    ]
    assert not undefined, f"{path.name} says these names are defined where they are not: {undefined}"

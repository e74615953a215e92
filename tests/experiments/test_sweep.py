"""Sweeps (``usm sweep``, :mod:`usm_dyn.experiments.sweep`) on real Dask processes: a
``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 started and
stopped here, and ``distributed.LocalCluster``. No mocks."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import usm_dyn
from usm_dyn.cli import main
from usm_dyn.errors import UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep import (
    LocalEngine,
    SchedulerEngine,
    SerialEngine,
    SweepDefinition,
    VaryError,
    parse_vary,
    read_table,
    run_sweep,
)

#: On one worker, so that the serial reference sweep is run once.
pytestmark = pytest.mark.xdist_group("sweep")

BIN = Path(sys.executable).parent
#: 6 samples of 11 s thesis-motion AIDC (compiled, about 0.3 s each; the step
#: is at 10 s): three drag scalings, the second of them negative, which the
#: model refuses, times two current draws.
FIXED = dict(controller="aidc", t_final=11.0, backend="compiled")
VARY = ("theta=scale:grid:0.8,1.2,1.5", "current=normal:0:0.05")
#: Columns that measure the machine, not the sample.
MEASURED = {"wall_time_s", "sample_wall_time_s", "worker"}


def definition(**changes) -> SweepDefinition:
    args = dict(scenario="thesis-motion", fixed=RunOptions(**FIXED), vary=VARY, samples=2, seed=7) | changes
    return SweepDefinition(**args)


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in MEASURED} for r in rows]


# ------------------------------------------------------------------ the grammar and the draws
def test_the_issue_forms_draw_what_they_say():
    """theta=scale:uniform:0.5:2 multiplies spec 3's theta by one factor in [0.5, 2];
    current=normal:0:0.1 draws each component from N(0, 0.1^2): checked on 4000 draws."""
    d = SweepDefinition(
        "thesis-motion",
        RunOptions(controller="aidc"),
        ("theta=scale:uniform:0.5:2", "current=normal:0:0.1"),
        samples=4000,
        seed=3,
    )
    samples = d.draw()
    default = usm_dyn.load("thesis").theta
    theta = np.array([s.options["theta"] for s in samples])
    factor = np.array([s.columns["theta_scale"] for s in samples])
    np.testing.assert_allclose(theta, factor[:, None] * default, rtol=1e-15)
    assert 0.5 <= factor.min() and factor.max() <= 2.0
    assert abs(factor.mean() - 1.25) < 0.02 and abs(factor.std() - 1.5 / 12**0.5) < 0.02  # U(0.5, 2)
    current = np.array([s.options["current"] for s in samples])
    assert np.all(np.abs(current.mean(axis=0)) < 0.005) and np.all(np.abs(current.std(axis=0) - 0.1) < 0.005)
    assert abs(np.corrcoef(current.T)[0, 1]) < 0.05  # components drawn apart
    # the same seed gives the same samples, another seed others
    assert [s.sample_id for s in d.draw()] == [s.sample_id for s in samples]
    other = SweepDefinition("thesis-motion", RunOptions(controller="aidc"), d.vary, samples=4000, seed=4).draw()
    assert other[0].sample_id != samples[0].sample_id


def test_grids_are_crossed_and_draws_repeat_per_point():
    d = SweepDefinition(
        "thesis-motion", RunOptions(), ("model_error=grid:0,0.3", "controller=grid:aidc,nrac,id"), seed=0
    )
    assert d.size() == 6
    assert [(s.options["model_error"], s.options["controller"]) for s in d.draw()] == [
        (0.0, "aidc"),
        (0.0, "nrac"),
        (0.0, "id"),
        (0.3, "aidc"),
        (0.3, "nrac"),
        (0.3, "id"),
    ]
    d = SweepDefinition(
        "thesis-motion",
        RunOptions(controller="aidc", model_error=0.2),
        ("run_seed=randint:0:9", "actuators=grid:ideal,t200"),
        samples=3,
        seed=0,
    )
    drawn = d.draw()
    assert [s.options["actuators"] for s in drawn] == ["ideal"] * 3 + ["t200"] * 3
    assert all(0 <= s.options["seed"] <= 9 and isinstance(s.options["seed"], int) for s in drawn)


def test_a_gain_scales_the_thesis_value():
    from usm_dyn.experiments.thesis_motion import controller_gains

    d = SweepDefinition("thesis-motion", RunOptions(controller="aidc"), ("gain.K_D=scale:grid:0.5,2",))
    K_D = controller_gains("aidc").K_D
    for s, f in zip(d.draw(), (0.5, 2.0)):
        np.testing.assert_array_equal(np.array(s.options["gains"]["K_D"]), f * K_D)
        np.testing.assert_array_equal(controller_gains("aidc", s.options["gains"]).K_D, f * K_D)


def test_a_sample_id_is_the_hash_of_its_parameters():
    a = definition().draw()
    assert len({s.sample_id for s in a}) == len(a)
    # 11 and 11.0 are one run; another fixed option is another sample
    assert [s.sample_id for s in definition(fixed=RunOptions(**{**FIXED, "t_final": 11})).draw()] == [
        s.sample_id for s in a
    ]
    assert definition(fixed=RunOptions(**{**FIXED, "t_final": 13.0})).draw()[0].sample_id != a[0].sample_id


@pytest.mark.parametrize(
    "text, says",
    [
        ("theta", "expected NAME=SPEC"),
        ("thetta=uniform:0:1", "did you mean 'theta'"),
        ("theta=uniform:2:1", "needs A < B"),
        ("theta=gauss:0:1", "unknown distribution 'gauss'"),
        ("theta=grid:0.5,1", "is a vector"),
        ("current=normal:0", "expected normal:MU:SIGMA"),
        ("current=normal:0:-1", "SIGMA >= 0"),
        ("run_seed=uniform:0:10", "takes int values"),
        ("controller=uniform:0:1", "takes str values"),
        ("controller=scale:uniform:0:1", "scale applies to numbers"),
        ("model_error=grid:0.1,0.1", "repeat"),
        ("model_error=loguniform:0:1", "0 < A < B"),
        ("stuck=grid:yes,maybe", "expected true or false"),
        ("model_error=linspace:0:1:1", "2 <= N"),
    ],
)
def test_a_bad_vary_says_what_was_expected(text, says):
    with pytest.raises(VaryError, match=says):
        parse_vary(text)


@pytest.mark.parametrize(
    "changes, says",
    [
        (dict(vary=("current=scale:uniform:0.5:2",), samples=2), "base value of current is zero"),
        (dict(vary=("theta=scale:uniform:0.5:2",), samples=None), "--samples: needed"),
        (dict(vary=("model_error=grid:0,0.1",), samples=5), "applies to random draws"),
        (dict(vary=("gain.K_X=scale:grid:1,2",), samples=None), "no such gain"),
        (
            dict(vary=("gain.K_D=scale:grid:1,2", "controller=grid:aidc,id"), samples=None, fixed=RunOptions()),
            "one controller",
        ),
        (dict(vary=("stuck=grid:true,false",), samples=None), "for thesis-valve only"),
        (dict(vary=(), samples=None), "nothing varies"),
    ],
)
def test_a_bad_sweep_fails_before_anything_runs(changes, says):
    with pytest.raises(UsmError, match=says):
        definition(**changes).draw()


def test_the_cli_refuses_a_bad_vary_before_it_runs(tmp_path, capsys):
    out = tmp_path / "never"
    code = main(
        ["sweep", "thesis-motion", "--samples", "2", "--vary", "theta=uniform:2:1", "--serial", "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: --vary theta=uniform:2:1: uniform:A:B needs A < B")
    assert not out.exists()


def test_a_sweep_whose_scheduler_is_unreachable_runs_again_into_its_folder(tmp_path):
    """Nothing ran, so the folder may take the same sweep again without --resume; not another one."""
    out = tmp_path / "again"
    one = definition(vary=("theta=scale:grid:1",), samples=None, fixed=RunOptions(**{**FIXED, "t_final": 0.5}))
    with socket.socket() as sock:  # a port that nothing listens on
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    with pytest.raises(UsmError, match="cannot reach the Dask scheduler"):
        run_sweep(one, out, engine=SchedulerEngine(address, timeout=1.0), progress=False)
    assert not (out / "rows.jsonl").exists()
    with pytest.raises(UsmError, match="holds a sweep already"):
        run_sweep(dataclasses.replace(one, seed=8), out, engine=SerialEngine(), progress=False)
    assert run_sweep(one, out, engine=SerialEngine(), progress=False).n_ok == 1
    with pytest.raises(UsmError, match="holds a sweep already"):  # now it has its row
        run_sweep(one, out, engine=SerialEngine(), progress=False)


# ------------------------------------------------------------------ real Dask processes
def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    pytest.fail(f"timed out waiting for {what}")


class DaskProcesses:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (no nannies: a
    killed worker stays dead, as a machine that fails)."""

    def __init__(self, folder: Path, n_workers: int):
        self.file = folder / "scheduler.json"
        self.logs = folder
        self.scheduler = self._start(
            ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(self.file)],
            "scheduler",
        )
        _wait_for(self.file.is_file, 60, "the scheduler file")
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [
            self._start(
                [
                    "worker",
                    self.address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--preload",
                    "usm_dyn.experiments.sweep.task",
                    "--name",
                    f"w{i}",
                ],
                f"worker{i}",
            )
            for i in range(n_workers)
        ]
        from distributed import Client

        self.client = Client(self.address, timeout=30)
        self.client.wait_for_workers(n_workers, timeout=60)

    def _start(self, args, name):
        log = open(self.logs / f"{name}.log", "wb")
        return subprocess.Popen(
            [str(BIN / "dask"), *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"},
        )

    def close(self):
        self.client.close()
        # The workers first: a worker stopping while its scheduler stops can hang in its close.
        for group in (self.workers, [self.scheduler]):
            for p in group:
                if p.poll() is None:
                    p.terminate()
            for p in group:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.fixture
def dask_processes(tmp_path):
    procs = DaskProcesses(tmp_path, 2)
    yield procs
    procs.close()


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory):
    """The reference: every sample in this process, without Dask."""
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(definition(), out, engine=SerialEngine(), keep_runs=True, progress=False)


@pytest.fixture(scope="module")
def failing_sweep(tmp_path_factory):
    """The grid's 1.2 point fails in its run (an integration that breaks down, here injected)."""
    from usm_dyn.errors import NonFiniteError
    from usm_dyn.experiments.sweep import task

    run = task.run_scenario

    def diverging(scenario, options, **kwargs):
        if abs(options.theta[0] / usm_dyn.load("thesis").theta[0] - 1.2) < 1e-12:
            raise NonFiniteError("t = 10.2 s: aidc control force is not finite", 10.2, "aidc control force")
        return run(scenario, options, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(task, "run_scenario", diverging)
        return run_sweep(
            definition(samples=1),
            tmp_path_factory.mktemp("failing"),
            engine=SerialEngine(),
            keep_runs=True,
            progress=False,
        )


def test_serial_sweep_rows_are_the_samples_and_a_bad_one_fails_alone(failing_sweep):
    serial_sweep = failing_sweep
    rows = read_table(serial_sweep.out_dir)
    samples = definition(samples=1).draw()
    assert [r["sample"] for r in rows] == list(range(3)) and [r["sample_id"] for r in rows] == [
        s.sample_id for s in samples
    ]
    failed = [r for r in rows if r["status"] == "failed"]
    assert [r["sample"] for r in failed] == [1]  # the grid's 1.2 point
    assert all(
        "NonFiniteError: t = 10.2 s: aidc control force" in r["error"] and r["rms_position_error_m"] is None
        for r in failed
    )
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 2 and all(r["error"] == "" and 0 < r["rms_position_error_m"] < 0.05 for r in ok)
    # the row is the run's: its metrics recomputed from the kept npz, and its parameters
    from usm_dyn.experiments.metrics import run_metrics

    for r in ok:
        run = usm_dyn.load_result(serial_sweep.out_dir / "runs" / f"{r['sample']:06d}-{r['sample_id']}.npz")
        assert run_metrics("x", run).rms_position_error_m == r["rms_position_error_m"]
        assert (
            run.meta["current"]
            == json.loads(r["params"])["current"]
            == [r["current_x"], r["current_y"], r["current_z"]]
        )
        np.testing.assert_allclose(run.meta["model"]["theta"], r["theta_scale"] * usm_dyn.load("thesis").theta)
    summary = (serial_sweep.out_dir / "summary.md").read_text()
    assert "3 of 3 (2 ok, 1 failed)" in summary and "| rms_position_error_m | 2 |" in summary
    assert {p.name for p in serial_sweep.files} >= {
        "summary.md",
        "metrics.png",
        "vs_theta_scale.png",
        "vs_current_x.png",
    }


def test_local_cluster_and_external_scheduler_give_the_serial_table(serial_sweep, dask_processes, tmp_path):
    reference = comparable(read_table(serial_sweep.out_dir))
    local = run_sweep(definition(), tmp_path / "local", engine=LocalEngine(2), progress=False)
    assert local.n_ok == 6 and comparable(read_table(local.out_dir)) == reference
    engine = SchedulerEngine(dask_processes.address)
    with engine:  # the caller's engine: run_sweep leaves it up for the next sweep, and the caller's block closes it
        external = run_sweep(definition(), tmp_path / "external", engine=engine, progress=False)
        assert engine.started
        again = run_sweep(definition(), tmp_path / "again", engine=engine, progress=False)
    assert not engine.started
    rows = read_table(external.out_dir)
    assert comparable(rows) == reference and comparable(read_table(again.out_dir)) == reference
    assert len({r["worker"] for r in rows}) == 2  # both workers ran samples


def test_a_killed_worker_loses_no_sample_and_repeats_none(dask_processes, tmp_path):
    """SIGKILL one worker while it runs a sample: the scheduler reruns it on the
    other, and the table has every sample exactly once."""
    # 30 s samples (about 0.7 s each), so that one is surely running when the worker dies
    d = definition(fixed=RunOptions(**{**FIXED, "t_final": 30.0}), vary=("theta=scale:uniform:0.8:1.2",), samples=4)
    client = dask_processes.client
    result = {}
    thread = threading.Thread(
        target=lambda: result.setdefault(
            "sweep", run_sweep(d, tmp_path / "killed", engine=SchedulerEngine(dask_processes.address), progress=False)
        )
    )
    thread.start()

    def busy():  # a worker with a sample in hand, and that sample's key
        for address, keys in client.processing().items():
            if any(str(k).startswith("usm-sample-") for k in keys):
                return address, keys
        return None

    address, keys = _wait_for(busy, 120, "a worker running a sample")
    name = client.scheduler_info()["workers"][address]["name"]
    victim = dask_processes.workers[int(str(name)[1:])]
    victim.send_signal(signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive() and result["sweep"].complete
    rows = read_table(tmp_path / "killed")
    assert [r["sample"] for r in rows] == [0, 1, 2, 3] and all(r["status"] == "ok" for r in rows)
    assert len((tmp_path / "killed" / "rows.jsonl").read_text().splitlines()) == 4  # no row twice
    (survivor,) = [p for p in dask_processes.workers if p is not victim]
    assert len(client.scheduler_info()["workers"]) == 1
    rerun = int(str(keys[0]).split("-")[2])
    assert rows[rerun]["worker"].endswith(f":{survivor.pid}")  # the killed worker's sample ran again


def test_resume_after_an_interrupted_sweep_runs_only_the_missing(serial_sweep, tmp_path):
    out = tmp_path / "interrupted"
    cmd = [
        str(BIN / "usm"),
        "sweep",
        "thesis-motion",
        "--controller",
        "aidc",
        "--t-final",
        "11",
        "--backend",
        "compiled",
        "--vary",
        VARY[0],
        "--vary",
        VARY[1],
        "--samples",
        "2",
        "--seed",
        "7",
        "--serial",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out / "rows.jsonl"
    _wait_for(lambda: journal.is_file() and len(journal.read_text().splitlines()) >= 1, 120, "a first row")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    kept = read_table(out)
    assert 1 <= len(kept) < 6, "the sweep finished before it was interrupted"
    with open(journal, "ab") as fh:  # and a crash in the middle of writing a row
        fh.write(b'{"sample": 5, "sample_id": "0123')
    # another definition may not resume it; a plain rerun may not overwrite it
    assert main([*cmd[1:-3], "--seed", "8", "--out", str(out), "--resume"]) == 2
    assert main([*cmd[1:]]) == 2
    resumed = run_sweep(definition(), out, engine=SerialEngine(), resume=True, progress=False)
    assert resumed.n_ran == 6 - len(kept) and resumed.complete
    assert comparable(read_table(out)) == comparable(read_table(serial_sweep.out_dir))
    assert len(journal.read_text().splitlines()) == 6


def test_in_closed_loop_the_current_is_the_plants_alone():
    """The plant meets the current; the controller's model, exact or wrong, does not know it."""
    from usm_dyn.experiments.thesis_motion import plant_and_model
    from usm_dyn.plant.model_error import ModelMismatch

    usm = usm_dyn.load("thesis")
    plant, model = plant_and_model(usm, None, (0.1, 0.0, -0.05))
    assert plant.current.tolist() == [0.1, 0.0, -0.05] and not model.current.any()
    plant, model = plant_and_model(usm, ModelMismatch(0.2, seed=1), (0.1, 0.0, -0.05))
    assert plant.current.tolist() == [0.1, 0.0, -0.05] and not model.current.any()
    assert plant.dynamic_parameters()[0] != model.dynamic_parameters()[0]  # and the model error stays


def test_a_lost_scheduler_interrupts_the_sweep_and_resume_runs_the_rest(dask_processes, tmp_path):
    """Kill the scheduler once a row is in: the sweep stops with EngineInterrupted (not
    failed rows), a second sweep into the folder meanwhile is refused, and --resume
    runs each unfinished sample once."""
    from usm_dyn.errors import EngineInterrupted

    out = tmp_path / "lost"
    # three numpy samples of about 2.5 s each on two workers: one is unfinished when the first row lands
    lost = definition(vary=(VARY[0],), samples=None, fixed=RunOptions(controller="aidc", t_final=10.4, backend="numpy"))
    outcome = {}

    def sweep():
        try:
            outcome["result"] = run_sweep(lost, out, engine=SchedulerEngine(dask_processes.address), progress=False)
        except BaseException as exc:  # noqa: BLE001 - the thread's outcome is the assertion
            outcome["error"] = exc

    thread = threading.Thread(target=sweep)
    thread.start()
    _wait_for(lambda: (out / "sweep.json").is_file(), 60, "the sweep's claim")
    with pytest.raises(UsmError, match="another sweep is running into this folder"):
        run_sweep(lost, out, engine=SerialEngine(), resume=True, progress=False)
    journal = out / "rows.jsonl"
    _wait_for(lambda: journal.is_file() and journal.read_text().count("\n") >= 1, 120, "a first row")
    dask_processes.scheduler.kill()
    thread.join(timeout=120)
    assert not thread.is_alive()
    assert isinstance(outcome.get("error"), EngineInterrupted), outcome
    assert "lost the Dask scheduler" in str(outcome["error"]) and outcome["error"].unfinished >= 1
    kept = read_table(out)
    assert 1 <= len(kept) < 3 and all(r["error"] == "" for r in kept)  # no sample marked failed
    resumed = run_sweep(lost, out, engine=SerialEngine(), resume=True, progress=False)
    assert resumed.complete and resumed.n_ran == 3 - len(kept) and resumed.n_failed == 0
    rows = read_table(out)
    assert sorted(r["sample"] for r in rows) == [0, 1, 2]
    assert len(journal.read_text().splitlines()) == 3  # each sample once


def test_out_on_a_users_folder_is_refused_and_left_untouched(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    files = {"summary.md": b"my notes\n", "results.parquet": b"not a sweep's"}
    for name, data in files.items():
        (mine / name).write_bytes(data)
    args = ["sweep", "thesis-motion", "--controller", "aidc", "--t-final", "0.2", "--vary", VARY[0], "--serial"]
    assert main([*args, "--out", str(mine)]) == 2
    assert "holds files that are not a sweep's" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in mine.iterdir()} == files
    assert main([*args, "--out", "/"]) == 2  # the root holds files too
    assert not Path("/sweep.json").exists()
    assert main([*args, "--out", str(tmp_path / "none"), "--resume"]) == 2  # nothing to resume
    assert not (tmp_path / "none").exists()


def test_retry_failed_reruns_the_failed_samples_and_a_damaged_journal_leaves_the_table(failing_sweep, tmp_path):
    """--resume alone keeps a failed row (it ran); --retry-failed runs it again,
    here without the injected failure. A journal that cannot be read is a
    UsmError that leaves the table as it was."""
    import shutil

    out = tmp_path / "retry"
    shutil.copytree(failing_sweep.out_dir, out)
    d = definition(samples=1)
    assert run_sweep(d, out, engine=SerialEngine(), resume=True, progress=False).n_ran == 0
    with pytest.raises(UsmError, match="--retry-failed: reruns the failed samples of a sweep; give --resume too"):
        run_sweep(d, out, engine=SerialEngine(), retry_failed=True, progress=False)
    retried = run_sweep(d, out, engine=SerialEngine(), resume=True, retry_failed=True, progress=False)
    assert retried.n_ran == 1 and retried.n_failed == 0
    rows = read_table(out)
    assert [r["status"] for r in rows] == ["ok"] * 3 and rows[1]["rms_position_error_m"] > 0

    table = (out / "results.parquet").read_bytes()
    (out / "rows.jsonl").unlink()
    (out / "rows.jsonl").mkdir()  # a folder where the journal belongs
    with pytest.raises(UsmError, match="cannot read the journal"):
        run_sweep(d, out, engine=SerialEngine(), resume=True, progress=False)
    assert (out / "results.parquet").read_bytes() == table


@pytest.mark.parametrize(
    "tail, says",
    [
        (["--t-final", "-1", "--vary", "theta=scale:grid:1,2"], "--t-final: expected a value > 0 s, got -1"),
        (["--rtol", "0", "--vary", "theta=scale:grid:1,2"], "--rtol: expected a value >= 1e-13, got 0"),
        (["--theta", "1,2", "--vary", "current=scale:grid:1,2"], "--theta: expected 4 numbers, got 2"),
        (["--vary", "actuators=grid:ideal,t300"], "--actuators: expected one of ['ideal', 't200'], got 't300'"),
        (["--vary", "model_error=uniform:0:2", "--samples", "2"], "--model-error: expected a value < 1, got 2"),
        (["--vary", "delay_samples=grid:1,2"], "a delay counts samples of the controller, so it needs --control-rate"),
    ],
    ids=["t_final", "rtol", "theta", "actuators", "model_error support", "delay without rate"],
)
def test_every_bad_value_is_refused_before_any_sample_runs(tail, says, tmp_path, capsys):
    """The fixed options and every varied value (a grid's each value, a
    distribution's support) are checked before the folder is claimed."""
    out = tmp_path / "s"
    assert main(["sweep", "thesis-motion", "--controller", "aidc", "--out", str(out), *tail, "--serial"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and says in err and err.count("\n") == 1
    assert not out.exists()

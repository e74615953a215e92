"""Named batches (the reports' and studies' runs) on the sweeps' runner: a file per run, failures kept, resumable."""

from __future__ import annotations

import pytest

from usm_dyn.errors import UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep import Batch, NamedRun, load_run, read_table, run_batch
from usm_dyn.simulation.result import SimulationResult


def test_a_batch_keeps_each_run_and_each_failure_with_what_it_got_to_and_resumes(tmp_path):
    ok = NamedRun("id_short", "thesis-motion", RunOptions(controller="id", t_final=0.1), {"case": "ideal"})
    slow = NamedRun("id_slow", "thesis-motion", RunOptions(controller="id", t_final=5.0), {"case": "slow"})
    batch = Batch("a test batch", (ok, slow))
    # A budget that only the short run meets: the long one stops, and keeps what it reached.
    first = run_batch(batch, tmp_path, budget_s=1e-3, only=("id_slow",), progress=False)
    assert first.n_ran == 1 and first.n_failed == 1
    record = load_run(tmp_path, "id_slow")
    assert record["status"] == "failed" and "wall-time budget of 0.001 s" in record["error"]
    assert 0.0 < record["t_reached_s"] < 5.0
    partial = record["partial"]
    assert partial["t"][-1] <= record["t_reached_s"] and partial["x"].shape == (partial["t"].size, 29)
    assert partial["u_T"].shape == (partial["t"].size, 10) and partial["eta_ee"].shape == (partial["t"].size, 6)
    assert load_run(tmp_path, "id_short") is None  # not run yet
    # The same batch again runs only what is missing.
    second = run_batch(batch, tmp_path, budget_s=30.0, progress=False)
    assert second.n_ran == 1 and second.n_ok == 1 and second.n_failed == 1
    result = load_run(tmp_path, "id_short")
    assert isinstance(result, SimulationResult) and result.t[-1] == 0.1 and result.meta["controller"]["name"] == "id"
    assert run_batch(batch, tmp_path, progress=False).n_ran == 0
    rows = read_table(tmp_path)
    assert [r["case"] for r in rows] == ["ideal", "slow"] and rows[0]["t_reached_s"] == 0.1
    summary = (tmp_path / "summary.md").read_text()
    assert "| id_short | ok |" in summary and "| id_slow | failed |" in summary and "## Failed runs" in summary
    assert load_run(tmp_path, "never_made") is None


def test_a_batch_refuses_bad_runs_before_anything_runs(tmp_path):
    with pytest.raises(UsmError, match="--control-rate: expected a value > 0"):
        NamedRun("bad", "thesis-motion", RunOptions(controller="id", control_rate=-5.0))
    with pytest.raises(UsmError, match="runs named twice"):
        Batch("twice", (NamedRun("a", "thesis-motion"), NamedRun("a", "thesis-motion")))
    with pytest.raises(UsmError, match="one scenario"):
        Batch("mixed", (NamedRun("a", "thesis-motion"), NamedRun("b", "thesis-valve")))
    batch = Batch("stuck", (NamedRun("a", "thesis-motion", RunOptions(stuck=True)),))
    with pytest.raises(UsmError, match="--stuck: for thesis-valve only"):
        run_batch(batch, tmp_path / "b", progress=False)
    assert not (tmp_path / "b" / "rows.jsonl").exists()

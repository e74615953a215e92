"""The study runner behind the docs' studies: one file per run, failures kept, resumable."""

from __future__ import annotations

import json

from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.experiments.studies.study import StudyRun, load_run, run_study
from usm_dyn.simulation.result import SimulationResult


def test_a_study_keeps_each_run_and_each_failure_and_resumes(tmp_path, capsys):
    ok = StudyRun("id_short", "id", 0.1, label="id", case="ideal")
    # A sample rate slower than the run is refused by the loop: the failure is a record, not a lost study.
    bad = StudyRun("id_bad", "id", 0.1, {"actuation": Actuation(control_rate=-5.0)}, label="id", case="bad")
    run_study((ok, bad), tmp_path, jobs=1, backend="numpy")
    result, record = load_run(tmp_path, "id_short"), load_run(tmp_path, "id_bad")
    assert isinstance(result, SimulationResult) and result.t[-1] == 0.1
    assert record["status"] == "failed" and "control_rate" in record["error"] and record["t_reached_s"] == 0.0
    assert json.loads((tmp_path / "id_bad.json").read_text()) == {k: v for k, v in record.items() if k != "partial"}
    assert load_run(tmp_path, "never_made") is None
    capsys.readouterr()
    # A second call makes nothing: both runs have their files.
    run_study((ok, bad), tmp_path, jobs=1, backend="numpy")
    assert capsys.readouterr().out == ""


def test_a_run_over_its_budget_is_stopped_and_recorded(tmp_path):
    run_study((StudyRun("id_slow", "id", 5.0),), tmp_path, jobs=1, backend="numpy", budget_s=0.0)
    record = load_run(tmp_path, "id_slow")
    assert record["status"] == "stopped" and "budget" in record["error"] and 0.0 < record["t_reached_s"] < 5.0
    # What it got to is kept: the samples end at the step where it stopped.
    partial = record["partial"]
    assert partial["t"][-1] <= record["t_reached_s"] and partial["x"].shape == (partial["t"].size, 29)
    assert partial["u_T"].shape == (partial["t"].size, 10)

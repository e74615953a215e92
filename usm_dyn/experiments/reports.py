"""The reports behind ``docs/thesis-motion`` and ``docs/thesis-valve`` (``usm report SCENARIO``).

A report is a :class:`~usm_dyn.experiments.sweep.definition.Batch` of named
runs, run by the sweeps' runner into ``OUT/batch`` (each run kept as
``OUT/batch/runs/<name>.npz``; an interrupted report resumes there), then
its figures and tables, drawn from the kept runs into ``OUT``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Callable

import numpy as np

from usm_dyn.errors import UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep.definition import Batch, NamedRun
from usm_dyn.experiments.sweep.runner import load_run, run_batch
from usm_dyn.simulation.result import SimulationResult

#: The folder of a report's runs, inside its output folder.
BATCH = "batch"


class Report(ABC):
    """The runs of one scenario's report, and what is drawn from them."""

    scenario: str
    #: What ``usm report --help`` says it runs.
    summary: str

    @abstractmethod
    def runs(self, t_final: float, backend: str, controllers: tuple[str, ...] | None) -> list[NamedRun]:
        """The named runs of the report."""

    @abstractmethod
    def write(
        self, out: Path, runs: dict[str, SimulationResult], failures: dict[str, str], log: Callable[[str], None]
    ) -> list[Path]:
        """The figures and tables of the finished runs (``failures``: name -> message)."""

    def make(
        self,
        out_dir,
        *,
        t_final: float = 100.0,
        backend: str = "numpy",
        jobs: int = 1,
        controllers: tuple[str, ...] | None = None,
        log: Callable[[str], None] = lambda m: None,
    ) -> list[Path]:
        """Run the report's batch into ``out_dir/batch`` (on ``jobs`` workers), then write its
        figures and tables into ``out_dir``.

        Returns:
            Every path written (the kept runs, the batch's summary, the figures and tables).
        """
        out = Path(out_dir)
        batch = Batch(f"usm report {self.scenario}", tuple(self.runs(t_final, backend, controllers)))
        log(f"running {', '.join(r.name for r in batch.runs)} ({jobs} at a time) ...")
        result = run_batch(batch, out / BATCH, jobs=jobs, progress=False)
        runs, failures = {}, {}
        for run in batch.runs:
            saved = load_run(out / BATCH, run.name)
            if isinstance(saved, SimulationResult):
                log(
                    f"  {run.name}: {saved.t[-1]:g} s in {saved.meta['wall_time_s']:.1f} s wall, "
                    f"{saved.meta['solver']['nfev']} evaluations"
                )
                runs[run.name] = saved
            else:
                failures[run.name] = saved["error"] if saved else "not run"
                log(f"  {run.name}: failed: {failures[run.name]}")
        kept = [out / BATCH / "runs" / f"{name}.npz" for name in runs]
        return kept + [result.table, *result.files] + self.write(out, runs, failures, log)


class ThesisMotionReport(Report):
    """Every controller of thesis 4.5, the figures of thesis 4.2-4.18 and the comparison table."""

    scenario = "thesis-motion"
    summary = (
        "run every controller (and both theta sets, both NRAC starts), write the runs, the figures of "
        "thesis 4.2-4.18 and the comparison table"
    )

    #: (name, controller, plant theta, initial estimate): the runs of thesis 4.5,
    #: each on its controller's default solver (its class's ``solver``).
    RUNS = (
        ("id", "id", None, None),
        ("aidc", "aidc", None, None),
        ("aidc_theta05", "aidc", (0.5, 0.5, 0.5, 0.5), None),
        ("sta", "sta", None, None),
        ("nrac", "nrac", None, None),
        ("nrac_theta0", "nrac", None, (1.0, 2.0, 50.0, 2.0, 2.0)),
    )

    def runs(self, t_final, backend, controllers):
        known = tuple(dict.fromkeys(c for _, c, _, _ in self.RUNS))
        chosen = set(known if controllers is None else controllers)
        unknown = sorted(chosen - set(known))
        if unknown:
            raise UsmError(f"--controllers: unknown {unknown}; expected a subset of {','.join(known)}")
        chosen.add("aidc")  # the others are compared with it
        return [
            NamedRun(
                name,
                self.scenario,
                RunOptions(controller=c, theta=theta, theta0=theta0, t_final=t_final, backend=backend),
                {"controller": c},
            )
            for name, c, theta, theta0 in self.RUNS
            if c in chosen
        ]

    def write(self, out, runs, failures, log):
        from usm_dyn.experiments.figures.motion import plot_damping, plot_inputs, plot_run, plot_theta_hat
        from usm_dyn.experiments.metrics import markdown_table, run_metrics, write_tables

        if "aidc" not in runs:
            raise UsmError(f"the AIDC run failed ({failures.get('aidc')}): the report compares every run with it")
        aidc, written = runs["aidc"], []
        for tag in ("id", "aidc", "sta", "nrac"):
            if tag in runs:
                written += plot_run(runs[tag], out, tag=tag, aidc=aidc)
        if "aidc_theta05" in runs:
            theta_default = np.array(aidc.meta["model"]["theta"])
            theta_05 = np.array(runs["aidc_theta05"].meta["model"]["theta"])
            written.append(
                plot_theta_hat(
                    [
                        ("theta = " + str(theta_default.tolist()), aidc, theta_default),
                        ("theta = 0.5", runs["aidc_theta05"], theta_05),
                    ],
                    "AIDC: theta_hat against theta (thesis fig. 4.5)",
                    out / "aidc_theta_hat.png",
                )
            )
            written.append(
                plot_damping([("theta default", aidc), ("theta = 0.5", runs["aidc_theta05"])], out / "aidc_D.png")
            )
        if {"nrac", "nrac_theta0"} <= set(runs):
            written.append(
                plot_inputs(
                    runs["nrac"],
                    "NRAC, theta_hat(0) = 0",
                    out / "nrac_inputs.png",
                    aidc=aidc,
                    extra=("NRAC, theta_hat(0) = [1, 2, 50, 2, 2]", runs["nrac_theta0"]),
                )
            )
            written.append(
                plot_theta_hat(
                    [
                        ("theta_hat(0) = 0", runs["nrac"], None),
                        ("theta_hat(0) = [1,2,50,2,2]", runs["nrac_theta0"], None),
                    ],
                    "NRAC: bound estimates (thesis fig. 4.15)",
                    out / "nrac_theta_hat.png",
                )
            )
        rows = [run_metrics(tag, res) for tag, res in runs.items()]
        log(markdown_table(rows))
        return written + write_tables(rows, out, stem="comparison")


#: The grid of the gain rule (spec §6): ``k_mu K_P`` and ``k_mu K_I`` of the
#: rate form's moment channels, around the chosen 1 and 4.5 /s.
GAIN_RULE_GRID = ((0.5, 1.0, 2.0, 3.0, 4.0), (2.25, 4.5, 9.0, 13.5, 18.0))


def fc_gain_rule(out_dir: str | Path, log: Callable[[str], None] = lambda m: None) -> Path:
    """Write ``fc_gain_rule.md``: the rule of spec §6 for the rate-form gains,
    checked on the grid :data:`GAIN_RULE_GRID` (the largest real part of the
    loop linearised at rest, on the free valve and on the lock, leaving out the
    zero modes of the integrators and the adaptation), and the step responses
    of the chosen gains (a constant 6 N m command from rest, both valves)."""
    from usm_dyn.controllers.interaction.force import RATE_FORM_GAINS, ConstantWrench, ForceGains
    from usm_dyn.controllers.loop.linearization import eigenvalues_at_rest
    from usm_dyn.experiments.thesis_valve import ValveTask, valve_loop
    from usm_dyn.storage import write_text_atomic

    k_mu = 450.0
    kp_grid, ki_grid = GAIN_RULE_GRID
    lines = [
        "# The rate-form force gains of thesis-valve (spec §6)",
        "",
        "Written by `usm report thesis-valve`. Moment channels: `K_P = kp / k_mu`, `K_I = ki / k_mu` "
        "(k_mu = 450 N m s/rad); force channels as `RATE_FORM_GAINS`. Each cell is the largest real part "
        "[1/s] of an eigenvalue of the closed loop linearised at rest (`eigenvalues_at_rest`), leaving out "
        "|lambda| < 1e-6 (the integrators' and the adaptation's zero modes); -0.130 is the reference filter's "
        "slowest mode, so a cell at -0.130 means every mode of the force loop is faster.",
        "",
    ]
    for stuck in (False, True):
        title = "Locked valve (k_lock = 1000 N m/rad, linearised at 40 s)" if stuck else "Free valve (at 25 s)"
        lines += [
            f"## {title}",
            "",
            "| kp \\ ki | " + " | ".join(f"{ki:g}" for ki in ki_grid) + " |",
            "|---|" + "---|" * len(ki_grid),
        ]
        for kp in kp_grid:
            cells = []
            for ki in ki_grid:
                gains = ForceGains(
                    K_P=np.append(RATE_FORM_GAINS.K_P.diagonal()[:3], [kp / k_mu] * 3),
                    K_I=np.append(RATE_FORM_GAINS.K_I.diagonal()[:3], [ki / k_mu] * 3),
                )
                loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(fc_gains=gains))
                ev = eigenvalues_at_rest(loop, x0, 40.0 if stuck else 25.0)
                top = ev[np.abs(ev) > 1e-6][0]
                cells.append(f"{top.real:+.3f}" + (f" ± {abs(top.imag):.1f}j" if abs(top.imag) > 1e-6 else ""))
            lines.append(f"| {kp:g} | " + " | ".join(cells) + " |")
        lines.append("")
    log("fc gain rule: eigenvalues done; step responses ...")
    lines += [
        "## Step responses of the chosen gains (kp = 1, ki = 4.5)",
        "",
        "A constant 6 N m command from rest (the lock engaged from t = 0 on the locked valve), BDF at "
        "rtol 1e-6: when the moment enters and stays in the 2 % band.",
        "",
        "| valve | settled within 2 % at [s] | peak / command | moment at 10 s [N m] |",
        "|---|---|---|---|",
    ]
    for stuck in (False, True):
        loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(stuck_time=0.0))
        loop.outer.wrench = ConstantWrench((0.0, 0.0, 0.0, 6.0, 0.0, 0.0))
        run = loop.run(x0, 12.0, method="BDF", rtol=1e-6, atol=1e-8, atol_velocity=1e-6, dt_out=0.01)
        moment = run.signals["h_ee"][:, 3]
        outside = np.flatnonzero(np.abs(moment - 6.0) > 0.12)
        settled = run.t[outside[-1] + 1] if outside.size else 0.0
        lines.append(
            f"| {'locked' if stuck else 'free'} | {settled:.2f} | {moment.max() / 6.0:.3f} | "
            f"{moment[np.argmin(np.abs(run.t - 10.0))]:.4f} |"
        )
    return write_text_atomic(Path(out_dir) / "fc_gain_rule.md", "\n".join(lines) + "\n")


class ThesisValveReport(Report):
    """Every case of thesis 5.5: the figures of thesis 5.5-5.13, the stuck valve, the force-gain rule, the table."""

    scenario = "thesis-valve"
    summary = (
        "run AIDC alone, IC and FC, IC without the valve, IC and FC with a stuck valve, the thesis's "
        "unprojected update, the printed force law and the modelled valve; write the runs, the figures of "
        "thesis 5.5-5.13, the stuck-valve figure, the force-gain rule and the summary table"
    )

    #: (name, the options of ``usm simulate thesis-valve``, duration or None for
    #: the report's): the runs of thesis 5.5 with the spec §6
    #: defaults (rate-form FC, projected AIDC update, elastic lock), then the two
    #: runs that show why those defaults: the thesis's unprojected update under IC
    #: (its drift and oscillation) and the pose form (5.5) with the gains (5.8),
    #: unstable on this valve: its oscillation grows from the moment command at
    #: 10 s until the thrust is thousands of newtons and the solver crawls at
    #: microsecond steps, so it runs to 10.5 s;
    #: and IC and FC with the valve in AIDC's model (``adapt_valve``), the
    #: alternative to the box that keeps the estimates true.
    RUNS = (
        ("aidc", RunOptions(controller="aidc"), None),
        ("ic", RunOptions(controller="ic"), None),
        ("fc", RunOptions(controller="fc"), None),
        ("ic_no_valve", RunOptions(controller="ic", without_valve=True), None),
        ("ic_stuck", RunOptions(controller="ic", stuck=True), None),
        ("fc_stuck", RunOptions(controller="fc", stuck=True), None),
        ("ic_unprojected", RunOptions(controller="ic", projection=False), None),
        ("fc_position", RunOptions(controller="fc", fc_law="position"), 10.5),
        ("ic_valve_model", RunOptions(controller="ic", adapt_valve=True), None),
        ("fc_valve_model", RunOptions(controller="fc", adapt_valve=True), None),
    )

    def runs(self, t_final, backend, controllers):
        if controllers is not None:
            raise UsmError(
                "--controllers applies to thesis-motion only; the valve report runs every case of thesis 5.5"
            )
        return [
            NamedRun(
                name,
                self.scenario,
                options.replace(t_final=t_final if t is None else min(t, t_final), backend=backend),
                {"controller": options.controller},
            )
            for name, options, t in self.RUNS
        ]

    def write(self, out, runs, failures, log):
        from usm_dyn.experiments.figures.valve import plot_inputs_with_without, plot_stuck, plot_valve_run
        from usm_dyn.experiments.metrics import valve_markdown, valve_metrics, write_valve_tables
        from usm_dyn.storage import write_text_atomic

        written = []
        for tag, res in runs.items():
            if tag != "ic_no_valve":
                written += plot_valve_run(res, out, tag=tag)
        if {"ic", "ic_no_valve"} <= set(runs):
            written.append(
                plot_inputs_with_without(runs["ic"], runs["ic_no_valve"], out / "inputs_with_without_valve.png")
            )
        if {"ic_stuck", "fc_stuck"} <= set(runs):
            written.append(plot_stuck(runs["ic_stuck"], runs["fc_stuck"], out / "stuck_valve.png"))
        written.append(fc_gain_rule(out, log))
        rows = [valve_metrics(tag, res) for tag, res in runs.items()]
        log(valve_markdown(rows))
        written += write_valve_tables(rows, out, stem="summary")
        if failures:
            text = "".join(f"- {tag}: {message}\n" for tag, message in failures.items())
            written.append(write_text_atomic(out / "failed_runs.md", "# Runs that failed\n\n" + text))
        return written


#: The reports by scenario (``usm report SCENARIO``).
REPORTS: dict[str, Report] = {r.scenario: r for r in (ThesisMotionReport(), ThesisValveReport())}

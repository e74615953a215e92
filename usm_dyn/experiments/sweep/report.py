"""A sweep's ``summary.md`` and figures, from its table.

``summary.md``: what ran (scenario, fixed options, what varied, engine),
counts, the quantiles of the main metrics over the samples that finished,
and the failures' messages. Figures: ``metrics.png`` (a histogram per main
metric) and ``vs_<column>.png`` (each main metric against each varied
column).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.experiments.sweep.task import STATUS_OK
from usm_dyn.storage import write_text_atomic

#: Quantiles of the summary table.
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
#: Failure messages listed in the summary (the table has them all).
MAX_FAILURES_LISTED = 20


def _values(rows, column, ok_only: bool = True) -> np.ndarray:
    """The finite values of ``column`` (of the rows that finished, with ``ok_only``)."""
    out = [r.get(column) for r in rows if not ok_only or r.get("status") == STATUS_OK]
    return np.array([v for v in out if isinstance(v, (int, float)) and math.isfinite(v)], dtype=float)


def _design(definition: dict) -> str:
    draws, size = definition["samples"] or 1, definition.get("size", 0)
    points = size // draws if draws else size
    if points <= 1:
        return f"{draws} random draws"
    return f"{points} grid points" + (f" x {draws} random draws each" if definition["samples"] else "")


def _batch_markdown(definition: dict, rows: list[dict], engine: str, wall_time_s: float) -> str:
    """The ``summary.md`` of a batch of named runs: a row per run."""
    scenario = definition["scenario"]
    metrics = get_scenario(scenario).main_metrics
    names = [r["name"] for r in definition["runs"]]
    by_name = {names[r["sample"]]: r for r in rows}
    ok = sum(r.get("status") == STATUS_OK for r in rows)
    lines = [
        f"# {definition['batch']} ({scenario})",
        "",
        f"- runs: {len(rows)} of {len(names)} ({ok} ok, {len(rows) - ok} failed)",
        f"- engine: {engine}; wall time of the last call {wall_time_s:.1f} s; the runs' own wall times sum to "
        f"{_values(rows, 'sample_wall_time_s', ok_only=False).sum():.1f} s",
        "",
        "| run | status | reached [s] | " + " | ".join(metrics) + " |",
        "|---|---|---|" + "---|" * len(metrics),
    ]
    for name in names:
        r = by_name.get(name)
        if r is None:
            lines.append(f"| {name} | not run | | " + " | " * len(metrics))
            continue
        cells = [f"{r[m]:.4g}" if isinstance(r.get(m), (int, float)) and math.isfinite(r[m]) else "-" for m in metrics]
        lines.append(
            f"| {name} | {r['status']} | {r.get('t_reached_s', float('nan')):.4g} | " + " | ".join(cells) + " |"
        )
    failed = [(n, by_name[n]) for n in names if n in by_name and by_name[n].get("status") != STATUS_OK]
    if failed:
        lines += ["", "## Failed runs", ""] + [f"- {n}: {r.get('error') or 'no message'}" for n, r in failed]
    return "\n".join(lines) + "\n"


def summary_markdown(definition: dict, rows: list[dict], varied: list[str], engine: str, wall_time_s: float) -> str:
    """The text of ``summary.md``."""
    if "batch" in definition:
        return _batch_markdown(definition, rows, engine, wall_time_s)
    scenario = definition["scenario"]
    ok = [r for r in rows if r.get("status") == STATUS_OK]
    failed = [r for r in rows if r.get("status") != STATUS_OK]
    defaults = RunOptions().to_dict()
    fixed = {k: v for k, v in definition["fixed"].items() if v != defaults[k]}
    lines = [
        f"# Sweep of {scenario}",
        "",
        f"- samples: {len(rows)} of {definition.get('size', len(rows))} ({len(ok)} ok, {len(failed)} failed)",
        f"- seed {definition['seed']}; {_design(definition)}",
        f"- varied: {', '.join('`' + v + '`' for v in definition['vary'])}",
        f"- fixed: {', '.join(f'{k} = {json.dumps(v)}' for k, v in fixed.items()) or 'the scenario defaults'}",
        f"- engine: {engine}; wall time of the last call {wall_time_s:.1f} s (a resumed sweep's last call only); "
        f"the samples' own wall times sum to {_values(rows, 'sample_wall_time_s', ok_only=False).sum():.1f} s",
        "",
        "## Main metrics over the samples that finished",
        "",
        "| metric | n | "
        + " | ".join("min" if q == 0 else "max" if q == 1 else f"{100 * q:g} %" for q in QUANTILES)
        + " | mean |",
        "|---|---|" + "---|" * (len(QUANTILES) + 1),
    ]
    for metric in get_scenario(scenario).main_metrics:
        v = _values(rows, metric)
        cells = (
            [f"{x:.3g}" for x in np.quantile(v, QUANTILES)] + [f"{v.mean():.3g}"]
            if v.size
            else ["-"] * (len(QUANTILES) + 1)
        )
        lines.append(f"| {metric} | {v.size} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Quantiles by linear interpolation (numpy); n counts the finite values (a settling time "
        "is NaN when the run never settles). Every metric is a column of `results.parquet`; the names "
        "are those of the summary CSV of `usm simulate --plot`.",
        "",
    ]
    if varied:
        lines += [
            "Varied columns: "
            + ", ".join(f"`{c}`" for c in varied)
            + (
                " (a `_scale` column holds the factor on the base value)."
                if any(c.endswith("_scale") for c in varied)
                else "."
            ),
            "",
        ]
    if failed:
        lines += ["## Failed samples", ""]
        for r in failed[:MAX_FAILURES_LISTED]:
            lines.append(f"- sample {r['sample']} (`{r['sample_id']}`): {r.get('error') or 'no message'}")
        if len(failed) > MAX_FAILURES_LISTED:
            lines.append(f"- ... and {len(failed) - MAX_FAILURES_LISTED} more (column `error` of the table)")
        lines.append("")
    return "\n".join(lines)


def write_report(
    out_dir: Path, definition: dict, rows: list[dict], varied: list[str], engine: str, wall_time_s: float
) -> list[Path]:
    """Write ``summary.md`` and the figures; return their paths."""
    out_dir = Path(out_dir)
    paths = [write_text_atomic(out_dir / "summary.md", summary_markdown(definition, rows, varied, engine, wall_time_s))]
    if "batch" not in definition and any(r.get("status") == STATUS_OK for r in rows):
        paths += _figures(out_dir, definition, rows, varied)
    return paths


def _log_scale(v: np.ndarray) -> bool:
    return v.size > 1 and v.min() > 0 and v.max() / v.min() > 100


def _loguniform_columns(vary: list[str]) -> set[str]:
    """The table columns of the options drawn log-uniformly: their axes are logarithmic."""
    from usm_dyn.experiments.sweep.vary import LogUniform, parse_vary

    return {
        c for text in vary for v in [parse_vary(text)] if isinstance(v.dist, LogUniform) for c in v.columns(v.size())
    }


def _figures(out_dir: Path, definition: dict, rows: list[dict], varied: list[str]) -> list[Path]:

    from usm_dyn.experiments.figures.base import save_figure, subplots

    scenario = definition["scenario"]
    log_x = _loguniform_columns(definition.get("vary", []))
    metrics = get_scenario(scenario).main_metrics
    ok = [r for r in rows if r.get("status") == STATUS_OK]
    cols = 3
    grid = (math.ceil(len(metrics) / cols), cols)
    fig, axes = subplots(*grid, figsize=(4 * cols, 3.2 * grid[0]), squeeze=False)
    for ax, metric in zip(axes.flat, metrics):
        v = _values(rows, metric)
        if v.size:
            bins = np.geomspace(v.min(), v.max(), 21) if _log_scale(v) else 20
            ax.hist(v, bins=bins, color="C0")
            if _log_scale(v):
                ax.set_xscale("log")
        ax.set_xlabel(metric)
        ax.set_ylabel("samples")
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    fig.suptitle(f"{scenario}: {len(ok)} samples")
    fig.tight_layout()
    paths = [save_figure(fig, out_dir / "metrics.png")]
    for column in varied:
        fig, axes = subplots(*grid, figsize=(4 * cols, 3.2 * grid[0]), squeeze=False)
        x = [r.get(column) for r in ok]
        categorical = any(isinstance(v, (str, bool)) for v in x)
        for ax, metric in zip(axes.flat, metrics):
            y = np.array([np.nan if r.get(metric) is None else r[metric] for r in ok], dtype=float)
            xs = [str(v) for v in x] if categorical else np.array(x, dtype=float)
            ax.plot(xs, y, "o", ms=3, alpha=0.7)
            finite = y[np.isfinite(y)]
            if _log_scale(finite):
                ax.set_yscale("log")
            if not categorical and column in log_x:
                ax.set_xscale("log")
            ax.set_xlabel(column)
            ax.set_ylabel(metric)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        fig.suptitle(f"{scenario}: main metrics against {column}")
        fig.tight_layout()
        paths.append(save_figure(fig, out_dir / f"vs_{column}.png"))
    return paths

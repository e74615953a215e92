"""Issue 17's rows: a sweep's parallel efficiency and the engine's overhead per sample.

64 samples of 20 s thesis-motion with AIDC on the compiled backend (theta
scaled by U(0.5, 2), current components from N(0, 0.1^2), seed 0), run three
ways in one run of this module: in this process without Dask (the serial
engine: the work alone), on a LocalCluster of 1 worker and of 2 workers.
The clusters are started before the clock starts (their start-up is reported
apart). Targets: parallel efficiency ``T_1 / (2 T_2)`` above 80 % on 2 cores;
engine overhead per sample at most 5 % of a sample. The overhead is measured
two ways: on 1 worker, the time running samples less the sum of the samples'
own times (scheduling, transfer, the row's writing), and against the serial
engine, ``(T_1 - T_serial) / 64``, which also counts any slowing of a sample
by running it in a worker process.

``python -m benchmarks.sweep`` runs this section alone and replaces it in
``benchmarks/results.md`` (``python -m benchmarks`` runs it as section 10).
"""

from __future__ import annotations

import datetime
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep import LocalEngine, SerialEngine, SweepDefinition, run_sweep
from usm_dyn.storage import write_text_atomic

SAMPLES = 64
T_FINAL = 20.0
EFFICIENCY_TARGET = 0.80
OVERHEAD_TARGET = 0.05
TITLE = "## 10. Sweeps on Dask"


def definition(samples: int = SAMPLES) -> SweepDefinition:
    return SweepDefinition(
        "thesis-motion",
        RunOptions(controller="aidc", t_final=T_FINAL, backend="compiled"),
        ("theta=scale:uniform:0.5:2", "current=normal:0:0.1"),
        samples=samples,
        seed=0,
    )


def _timed(engine, out: Path) -> dict:
    from usm_dyn.experiments.sweep import read_table

    start = time.perf_counter()
    with engine:
        up = time.perf_counter() - start
        result = run_sweep(definition(), out, engine=engine, progress=False)
    if result.n_ok != SAMPLES:
        raise RuntimeError(f"{result.n_failed} samples failed; see {out / 'summary.md'}")
    rows = read_table(out)
    return {
        "startup_s": up,
        "wall_s": result.wall_time_s,
        "run_s": result.run_time_s,
        "sample_s": float(np.sum([r["sample_wall_time_s"] for r in rows])),
        "metrics": [r["rms_position_error_m"] for r in rows],
    }


#: Runs of each engine, alternated; the best wall time counts (the machine is shared).
REPEATS = 2


def sweep_section() -> dict:
    with tempfile.TemporaryDirectory(prefix="usm-bench-sweep-") as tmp:
        tmp = Path(tmp)
        run_sweep(definition(1), tmp / "warm", engine=SerialEngine(), progress=False)  # builds the library
        runs = {"serial": [], "1": [], "2": []}
        for repeat in range(REPEATS):
            for key in runs:
                engine = SerialEngine() if key == "serial" else LocalEngine(int(key))
                runs[key].append(_timed(engine, tmp / f"{key}-{repeat}"))
        out = {}
        for key, timed in runs.items():
            out[key] = min(timed, key=lambda v: v["wall_s"])
            out[key]["all_wall_s"] = [v["wall_s"] for v in timed]
        reference = runs["serial"][0]["metrics"]
        out["same_metrics"] = all(v["metrics"] == reference for timed in runs.values() for v in timed)
        return out


def render_sweep(r: dict) -> list[str]:
    serial, one, two = r["serial"], r["1"], r["2"]
    efficiency = one["wall_s"] / (2 * two["wall_s"])
    running = one["run_s"] / (2 * two["run_s"])
    per_sample = one["sample_s"] / SAMPLES
    overhead = (one["run_s"] - one["sample_s"]) / SAMPLES
    in_worker = (one["run_s"] - serial["run_s"]) / SAMPLES
    in_worker_share = in_worker / (serial["sample_s"] / SAMPLES)
    verdict = lambda ok: "**hit**" if ok else "**missed**"  # noqa: E731
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return [
        TITLE,
        "",
        f"Measured {now} (by `python -m benchmarks.sweep` when this differs from the date at the top: its three "
        f"runs are then one run of their own). {SAMPLES} samples of {T_FINAL:g} s thesis-motion with AIDC on the "
        "compiled backend "
        "(`usm sweep thesis-motion --controller aidc --backend compiled --t-final 20 --samples 64 --seed 0 "
        "--vary theta=scale:uniform:0.5:2 --vary current=normal:0:0.1`), the library built before. Wall time "
        "of `run_sweep` (draw, run, journal and table, summary and figures); the LocalCluster started before the "
        f"clock. Each engine ran {REPEATS} times, alternated, and the best counts (as the per-call times "
        "above: the machine is shared).",
        "",
        "| engine | start-up [s] | sweep wall [s] | of which running samples [s] | sum of sample times [s] | "
        "wall per sample [s] |",
        "|---|---:|---:|---:|---:|---:|",
        *(
            f"| {label} | {v['startup_s']:.2f} | {v['wall_s']:.1f} | {v['run_s']:.1f} | {v['sample_s']:.1f} | "
            f"{v['wall_s'] / SAMPLES:.3f} |"
            for label, v in (
                ("serial (this process, no Dask)", serial),
                ("LocalCluster, 1 worker", one),
                ("LocalCluster, 2 workers", two),
            )
        ),
        "",
        f"- Parallel efficiency, 2 workers against 1: T_1 / (2 T_2) = {one['wall_s']:.1f} / (2 x "
        f"{two['wall_s']:.1f}) = **{100 * efficiency:.1f} %** (target > {100 * EFFICIENCY_TARGET:g} %): "
        f"{verdict(efficiency > EFFICIENCY_TARGET)}. Every run's wall: 1 worker "
        f"{', '.join(f'{w:.1f}' for w in one['all_wall_s'])} s, 2 workers "
        f"{', '.join(f'{w:.1f}' for w in two['all_wall_s'])} s. On the running of the samples alone (without the "
        f"summary and figures, the same for both): {100 * running:.1f} %.",
        f"- Engine overhead per sample (scheduling, transfer, the row's journal line and table rewrite), on 1 "
        f"worker: (time running samples - sum of the samples' own times) / {SAMPLES} = {1e3 * overhead:.1f} ms, "
        f"**{100 * overhead / per_sample:.1f} %** of a sample's {per_sample:.3f} s (target <= "
        f"{100 * OVERHEAD_TARGET:g} %): {verdict(overhead / per_sample <= OVERHEAD_TARGET)}. A sample's own time is "
        f"measured in the worker around the whole sample (model load, run, metrics). The serial floor (journal and "
        f"table alone): {1e3 * (serial['run_s'] - serial['sample_s']) / SAMPLES:.1f} ms. Against the serial "
        f"engine, which also counts any slowing of the sample itself in a worker process: (T_1 - T_serial) / "
        f"{SAMPLES}, on the time running samples, = {1e3 * in_worker:.0f} ms, **{100 * in_worker_share:.1f} %** "
        f"of a serial sample's {serial['sample_s'] / SAMPLES:.3f} s: {verdict(in_worker_share <= OVERHEAD_TARGET)}. "
        f"Every serial run's wall: {', '.join(f'{w:.1f}' for w in serial['all_wall_s'])} s. Once per sweep: the "
        f"LocalCluster's start-up ({one['startup_s']:.1f} s for 1 worker, {two['startup_s']:.1f} s for 2, the "
        f"workers' imports included), the draw, the summary and figures "
        f"({one['wall_s'] - one['run_s']:.1f} s).",
        f"- The three tables have the same metrics, bit for bit: {'yes' if r['same_metrics'] else 'NO'}.",
        "",
    ]


def replace_section(text: str, section: list[str]) -> str:
    """``text`` (results.md) with section 10 replaced, or inserted before the targets."""
    body = "\n".join(section)
    if TITLE in text:
        head, rest = text.split(TITLE, 1)
        end = rest.find("\n## ")
        return head + body + ("\n" + rest[end + 1 :] if end >= 0 else "")
    marker = "## Targets"
    return text.replace(marker, body + "\n" + marker, 1) if marker in text else text + "\n" + body


def main() -> int:
    from benchmarks.__main__ import RESULTS

    text = render_sweep(sweep_section())
    print("\n".join(text))
    path = RESULTS
    print(f"wrote {write_text_atomic(path, replace_section(path.read_text(), text))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Monte Carlo and parameter sweeps on Dask (``usm sweep``).

A sweep runs one scenario many times: the options of ``usm simulate`` fixed,
some of them (and the controller's gains) varied by ``--vary NAME=SPEC``
(:mod:`usm_dyn.experiments.sweep.vary`), every sample drawn up front from one seed
(:mod:`usm_dyn.experiments.sweep.definition`). Samples run on an
:class:`~usm_dyn.experiments.sweep.engines.Engine`: this process, a Dask ``LocalCluster``
or an existing Dask cluster; the rows stream into ``results.parquet``
(:mod:`usm_dyn.experiments.sweep.table`), with ``summary.md`` and figures at the end.

Example::

    from usm_dyn.experiments.options import RunOptions
    from usm_dyn.experiments.sweep import LocalEngine, SweepDefinition, run_sweep

    sweep = SweepDefinition("thesis-motion", RunOptions(controller="aidc", t_final=20, backend="compiled"),
                            vary=("theta=scale:uniform:0.5:2", "current=normal:0:0.1"), samples=64, seed=0)
    if __name__ == "__main__":  # the workers are new processes that import this script
        result = run_sweep(sweep, "sweeps/aidc-theta", engine=LocalEngine(2))

Layer: part of experiments; it may import every layer but the CLI.
"""

from usm_dyn.experiments.sweep.definition import Batch, NamedRun, Sample, SweepDefinition, sample_id
from usm_dyn.experiments.sweep.engines import DaskEngine, Engine, LocalEngine, SchedulerEngine, SerialEngine
from usm_dyn.experiments.sweep.runner import SweepResult, load_run, run_batch, run_sweep
from usm_dyn.experiments.sweep.table import read_table
from usm_dyn.experiments.sweep.vary import PARAMETERS, Vary, VaryError, parse_vary

__all__ = [
    "Batch",
    "NamedRun",
    "load_run",
    "run_batch",
    "PARAMETERS",
    "DaskEngine",
    "Engine",
    "LocalEngine",
    "Sample",
    "SchedulerEngine",
    "SerialEngine",
    "SweepDefinition",
    "SweepResult",
    "Vary",
    "VaryError",
    "parse_vary",
    "read_table",
    "run_sweep",
    "sample_id",
]

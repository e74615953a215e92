"""Monte Carlo and parameter sweeps on Dask (``usm sweep``).

A sweep runs one scenario many times: the options of ``usm simulate`` fixed,
some of them (and the controller's gains) varied by ``--vary NAME=SPEC``
(:mod:`usm_dyn.sweep.vary`), every sample drawn up front from one seed
(:mod:`usm_dyn.sweep.definition`). Samples run on an
:class:`~usm_dyn.sweep.engines.Engine`: this process, a Dask ``LocalCluster``
or an existing Dask cluster; the rows stream into ``results.parquet``
(:mod:`usm_dyn.sweep.table`), with ``summary.md`` and figures at the end.

Example::

    from usm_dyn.scenario_runs import RunOptions
    from usm_dyn.sweep import LocalEngine, SweepDefinition, run_sweep

    sweep = SweepDefinition("thesis-motion", RunOptions(controller="aidc", t_final=20, backend="compiled"),
                            vary=("theta=scale:uniform:0.5:2", "current=normal:0:0.1"), samples=64, seed=0)
    result = run_sweep(sweep, "sweeps/aidc-theta", engine=LocalEngine(2))
"""

from usm_dyn.sweep.definition import Sample, SweepDefinition, sample_id
from usm_dyn.sweep.engines import DaskEngine, Engine, LocalEngine, SchedulerEngine, SerialEngine
from usm_dyn.sweep.runner import SweepResult, run_sweep
from usm_dyn.sweep.table import read_table
from usm_dyn.sweep.vary import PARAMETERS, Vary, VaryError, parse_vary

__all__ = [
    "PARAMETERS", "DaskEngine", "Engine", "LocalEngine", "Sample", "SchedulerEngine", "SerialEngine",
    "SweepDefinition", "SweepResult", "Vary", "VaryError", "parse_vary", "read_table", "run_sweep", "sample_id",
]

"""Experiments: the named scenarios and everything that runs, measures and reports them.

The scenarios (spec §5, §6 and the passive robot) as objects, the options of a
run and the one path that runs it (:mod:`~usm_dyn.experiments.runs`), the
metrics and figures of a run, the reports and studies behind ``docs/``, and
the sweeps on Dask (:mod:`~usm_dyn.experiments.sweep`).

Layer: experiments may import every layer but the CLI.
"""

"""
A small sweep: AIDC against the plant's drag
============================================

Eight samples of thesis-motion with AIDC on the compiled backend, each on a plant whose drag
coefficients are spec §3's scaled by one factor in [0.5, 2] (``theta=scale:uniform:0.5:2``),
run here in this process (:class:`~usm_dyn.experiments.sweep.SerialEngine`; ``usm sweep`` runs the same
definition on a Dask cluster, one worker per core, and a script does so with ``LocalEngine`` under
``if __name__ == "__main__":``). The folder holds the table (``results.parquet``), a summary and
figures; the table is read back here.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep import SerialEngine, SweepDefinition, read_table, run_sweep

definition = SweepDefinition(
    scenario="thesis-motion",
    fixed=RunOptions(controller="aidc", t_final=30.0, backend="compiled"),
    vary=("theta=scale:uniform:0.5:2",),
    samples=8,
    seed=0,
)
out = Path(tempfile.mkdtemp()) / "sweep"
result = run_sweep(definition, out, engine=SerialEngine(), progress=False)
print(f"{result.n_ok} of {result.n_samples} samples ok in {result.wall_time_s:.1f} s of wall ({result.engine})")
print("the folder:", " ".join(sorted(p.name for p in out.iterdir())))

# %%
# The table, one row per sample.
rows = read_table(out)
columns = ["theta_scale", "rms_position_error_m", "max_abs_u_T_N", "energy_J"]
print(" | ".join(columns))
for row in sorted(rows, key=lambda r: r["theta_scale"]):
    print(" | ".join(f"{row[c]:.4g}" for c in columns))

fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
scale = [r["theta_scale"] for r in rows]
a.plot(scale, [r["rms_position_error_m"] for r in rows], "o")
a.set_xlabel("drag scale [-]")
a.set_ylabel("RMS position error [m]")
b.plot(scale, [r["energy_J"] for r in rows], "o")
b.set_xlabel("drag scale [-]")
b.set_ylabel("energy [J]")
fig.tight_layout()

"""
The generated controller step, called from C
============================================

``usm codegen --controller id --rate 100 --out DIR`` writes one sample of the discrete-time
controller (reference filter, IK, law, allocation, the update of its states) as a folder that
builds for a microcontroller with nothing else (spec §11). Here a ten-line C program calls it at
every sample of two seconds of thesis-motion around the step, on measurements recorded from a
simulated run, and its commands are held against the Python controller's, computed with the same
inputs (:class:`usm_dyn.controllers.loop.step.ControllerStep`).
"""

import subprocess
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from usm_dyn.cli import main
from usm_dyn.experiments.embedded import controller_step, recorded_measurements

folder = Path(tempfile.mkdtemp())
main(["codegen", "--controller", "id", "--rate", "100", "--out", str(folder)])
print("the folder:", " ".join(sorted(p.name for p in folder.iterdir())))

# %%
# The program: it reads the parameters and, per sample, a measurement and a reference; makes its
# states from the first measurement; then at every sample calls the step and prints the commands.
PROGRAM = r"""
#include <stdio.h>
#include "usm_thesis_id_step.h"
#define P(name) USM_THESIS_ID_STEP_##name
typedef usm_thesis_id_step_real real;
static real params[P(N_PARAMS)], y[P(N_MEASUREMENT)], r[P(N_REFERENCE)], work[P(WORK)];
static real state[P(N_STATE)], state_next[P(N_STATE)], u_T[P(N_U_T)], u_J[P(N_U_J)];
static void read(real *a, int n) { for (int i = 0; i < n; i++) if (scanf("%lf", &a[i]) != 1) a[i] = 0; }
int main(void) {
    int samples; if (scanf("%d", &samples) != 1) return 1;
    read(params, P(N_PARAMS));
    for (int k = 0; k < samples; k++) {
        read(y, P(N_MEASUREMENT)); read(r, P(N_REFERENCE));
        if (k == 0 && usm_thesis_id_step_initial_state(y, state, work) != USM_STEP_OK) return 2;
        if (usm_thesis_id_step(y, r, state, params, u_T, u_J, state_next, work) != USM_STEP_OK) return 3;
        for (int i = 0; i < P(N_U_T); i++) printf("%.17g ", u_T[i]);
        printf("\n");
        for (int i = 0; i < P(N_STATE); i++) state[i] = state_next[i];
    }
    return 0;
}
"""
(folder / "main.c").write_text(PROGRAM)
sources = [str(p) for p in folder.glob("*.c")]
subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", *sources, "-lm", "-o", str(folder / "run")], check=True)

# %%
# Two seconds around the step of thesis-motion (at t = 10 s), measured on a simulated run.
step, _ = controller_step("id", rate=100.0)
t, measurements, references = recorded_measurements(step, 9.5, 200)


def line(values) -> str:
    return " ".join(f"{v:.17g}" for v in values)


text = [str(len(t)), line(step.packed_parameters())]
text += [
    line(np.concatenate([step.measurement(step.loop.initial_state(y)), r])) for y, r in zip(measurements, references)
]
out = subprocess.run([str(folder / "run")], input="\n".join(text), capture_output=True, text=True, check=True)
u_T_c = np.loadtxt(out.stdout.splitlines())

# %%
# The Python controller on the same inputs.
state, u_T_py = step.initial_state(measurements[0]), []  # from the plant's state, as the C from its measurement
for y, r in zip(measurements, references):
    sample = step.step(step.measurement(step.loop.initial_state(y)), r, state)
    u_T_py.append(sample.u_T)
    state = sample.state_next
u_T_py = np.array(u_T_py)
print(f"largest difference of u_T, C against Python: {np.abs(u_T_c - u_T_py).max():.1e} N")

fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
a.step(t, u_T_c, where="post")
a.set_ylabel("u_T from the C step [N]")
b.semilogy(t, np.abs(u_T_c - u_T_py).max(axis=1) + 1e-18, ".")
b.set_ylabel("|u_T,C - u_T,Python| [N]")
b.set_xlabel("t [s]")
fig.tight_layout()

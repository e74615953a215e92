"""Software in the loop: the generated controller step against the generated robot, the whole run in C.

:func:`write_sil` writes, beside the controller step of
:func:`usm_dyn.codegen.embedded.write_controller`:

- ``<step>_plant.c/.h``: casadi's code of the simulated robot
  (:mod:`usm_dyn.codegen.generators.sil`: the plant with the actuators of
  spec §9, and the recorded signals);
- ``<step>_sil.c/.h``: ``<step>_sil_run``, the sampled closed loop of spec §9
  and §11 in C. At each sample ``k / rate`` the step reads the plant's state,
  its command enters a delay line of ``delay`` samples (the actuators receive
  zero before the first command has passed it), and the plant and the lagged
  actuators are integrated over the period under the held command with
  ``steps_per_sample`` fixed steps of the Bogacki-Shampine scheme, the
  scheme of scipy's ``RK23`` that the Python sampled loop runs at a
  ``fixed_step`` (:meth:`ClosedLoop.run <usm_dyn.controllers.loop.closed_loop.ClosedLoop.run>`);
- ``sil_main.c``: the program ``sil`` that runs a run described by an input
  file (:func:`write_sil_input`) and writes its CSV (:func:`read_sil_csv`).

:class:`SilLibrary` is the same C compiled for the host and called through
ctypes: the compiled backend's sampled loop (:func:`cached_sil`, in the
codegen cache) and the SIL tests. Every file is regenerated from the same
inputs (``usm codegen --controller C --rate HZ [--allocation qp] --sil --out DIR``, or
:func:`write_sil` and :func:`build`); none is to be edited.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from usm_dyn.codegen.build import _mark_parameters_used, c_work_size, include_guarded, signature
from usm_dyn.codegen.compiler.cache import cflags, ensure_library
from usm_dyn.codegen.compiler.toolchain import cache_root, compiler
from usm_dyn.codegen.embedded import STATUS, _banner, step_name, write_controller
from usm_dyn.codegen.embedded_measure import compile_objects
from usm_dyn.codegen.generators.groups import generator_sources
from usm_dyn.codegen.generators.sil import SilLayout, plant_function, signals_function
from usm_dyn.controllers.loop.step import ControllerStep
from usm_dyn.errors import CodegenError, ParameterError
from usm_dyn.storage import write_text_atomic
from usm_dyn.version import __version__

#: The run's status codes beyond the step's (``USM_STEP_*``): what ``<step>_sil_run`` returns.
SIL_STATUS = {"PLANT_NONFINITE": (10, "the plant's state or its rate came out non-finite")}


def status_text(status: int) -> str:
    """``status N: <what it means>`` of a run's status code (the step's :data:`~usm_dyn.codegen.embedded.STATUS`
    or :data:`SIL_STATUS`)."""

    meaning = {code: text for code, text in (*STATUS.values(), *SIL_STATUS.values())}.get(status, "unknown")
    return f"status {status}: {meaning}"


#: The columns of the SIL program's CSV, before the plant's state and the commands.
CSV_TIME = "t"


def _c_function(f: ca.Function, name: str) -> tuple[str, str]:
    """casadi's C of ``f`` (double; casadi's own ``long long`` indices, so that ``casadi.external``
    loads its functions from the library), its header guarded."""
    with tempfile.TemporaryDirectory() as tmp:
        options = {"with_header": True, "casadi_int": "long long int", "casadi_real": "double"}
        cg = ca.CodeGenerator(name + ".c", options)
        for g in f if isinstance(f, (list, tuple)) else [f]:
            cg.add(g)
        cg.generate(tmp + "/")
        source = _mark_parameters_used((Path(tmp) / (name + ".c")).read_text())
        header = include_guarded(name + ".h", (Path(tmp) / (name + ".h")).read_text())
    return source, header


def work_sizes(step_work: int, plant_sz_w: int, sil: SilLayout) -> dict:
    """The reals of work of ``<step>_sil_run`` (``run`` + ``delay * run_per_delay``) and of
    ``<step>_sil_advance`` (``advance``): the one statement of how the driver carves its work
    (the step's, the plant's, the RK stages, the plant state and rate, the command, the robot's
    inputs, the delay line, the controller's states, a zero command, the measurement)."""
    nu = sil.step.loop.plant.n_thrusters + sil.step.loop.plant.n_joints
    n_state = ControllerStep.size_of(sil.step.state_layout)
    return {
        "run": step_work + plant_sz_w + 7 * sil.n_xa + 4 * nu + 2 * n_state,
        "run_per_delay": nu,
        "advance": plant_sz_w + 5 * sil.n_xa,
    }


def _driver(name: str, sil: SilLayout, plant: ca.Function, plant_sz_w: int, work: dict) -> tuple[str, str]:
    step = sil.step
    P = name.upper()
    m, n = step.loop.plant.n_thrusters, step.loop.plant.n_joints
    nxa, nx, nm = sil.n_xa, sil.n_x, sil.n_meas
    header = f"""#ifndef {P}_SIL_H
#define {P}_SIL_H

#include "{name}.h"

#define {P}_SIL_NX {nx} /* the plant's state x (spec section 1) */
#define {P}_SIL_NM {nm} /* what the step measures, the first NM of xa: x, then with a contact the sensor's h_m */
#define {P}_SIL_NXA {nxa} /* x, h_m, the lagged actuators' states, the contact's states */
#define {P}_SIL_N_PLANT_PARAMS {ControllerStep.size_of(sil.plant_layout)}
/* Reals of work a run needs beyond its outputs (delay: samples of delay). */
#define {P}_SIL_WORK(delay) ({work["run"]} + (delay) * {work["run_per_delay"]})
#define {P}_SIL_PLANT_NONFINITE {SIL_STATUS["PLANT_NONFINITE"][0]}

/* The sampled closed loop of software in the loop (usm_dyn.codegen.sil): n_samples samples of the step
 * at its rate, each followed by steps_per_sample Bogacki-Shampine steps of the plant under the held,
 * delayed command. Row r of the records is sample k = r * stride (and a last row at k = n_samples):
 *   rec_xa (NXA): the robot's states at the row's time;
 *   rec_meas (NM), rec_state (N_STATE): the measurement and the controller's states of the sample in
 *   force there (the last row: of the last sample);
 *   rec_cmd (m + n): the step's command there; rec_applied (m + n): the delayed command held from there;
 *   rec_u (m + n): what the robot receives there (the last row: under the last held command).
 * references: n_samples rows of N_REFERENCE; state0: the controller's states at the start (NULL: from
 * the step's _initial_state). Returns 0, or a step's status / {P}_SIL_PLANT_NONFINITE with *failed the
 * sample where it happened (the records hold the rows before it). */
int {name}_sil_run(long n_samples, int steps_per_sample, int delay, long stride, const double *xa0,
    const double *state0, const double *references, const double *params, const double *plant_params,
    double *rec_xa, double *rec_meas, double *rec_state, double *rec_cmd, double *rec_applied, double *rec_u,
    long *failed, double *work);

/* One period of the plant under a held command u_cmd (m + n): xa (NXA) advanced in place by
 * steps_per_sample steps of h [s]; u (m + n): what the robot receives at the period's start.
 * work: {P}_SIL_ADVANCE_WORK reals. Returns 0, or {P}_SIL_PLANT_NONFINITE. (Processor in the loop:
 * the host's side of the run, between the samples the controller on the target takes.) */
#define {P}_SIL_ADVANCE_WORK {work["advance"]}
int {name}_sil_advance(double *xa, const double *u_cmd, int steps_per_sample, double h, const double *plant_params,
    double *u, double *work);

#endif /* {P}_SIL_H */
"""
    source = f"""#include "{name}_sil.h"
#include "{name}_plant.h"

#include <math.h>
#include <string.h>

#define NXA {nxa}
#define NM {nm}
#define NU {m + n}
#define NS {P}_N_STATE

static int plant(const double *xa, const double *u_cmd, const double *pp, double *xa_dot, double *u, double *w)
{{
    const double *arg[{plant.sz_arg()}];
    double *res[{plant.sz_res()}];
    int i;
    arg[0] = xa;
    arg[1] = u_cmd;
    arg[2] = u_cmd + {m};
    arg[3] = pp;
    res[0] = xa_dot;
    res[1] = u;
    res[2] = u + {m};
    if ({name}_plant(arg, res, 0, w, 0) != 0) return 1;
    for (i = 0; i < NXA; i++)
        if (!isfinite(xa_dot[i])) return 1;
    return 0;
}}

/* One step of scipy's RK23 (Bogacki-Shampine) with its error control off, in its order of operations. */
static int rk23(double *xa, double h, const double *u_cmd, const double *pp, double *k, double *u, double *w)
{{
    double *k1 = k, *k2 = k + NXA, *k3 = k + 2 * NXA, *y = k + 3 * NXA;
    int i;
    if (plant(xa, u_cmd, pp, k1, u, w)) return 1;
    for (i = 0; i < NXA; i++) y[i] = xa[i] + k1[i] * 0.5 * h;
    if (plant(y, u_cmd, pp, k2, u, w)) return 1;
    for (i = 0; i < NXA; i++) y[i] = xa[i] + k2[i] * 0.75 * h;
    if (plant(y, u_cmd, pp, k3, u, w)) return 1;
    for (i = 0; i < NXA; i++) xa[i] = xa[i] + h * (k1[i] * (2.0 / 9.0) + k2[i] * (1.0 / 3.0) + k3[i] * (4.0 / 9.0));
    for (i = 0; i < NXA; i++)
        if (!isfinite(xa[i])) return 1;
    return 0;
}}

static void record(long r, const double *xa, const double *meas, const double *s, const double *cmd,
    const double *held, const double *u, double *rec_xa, double *rec_meas, double *rec_state, double *rec_cmd,
    double *rec_applied, double *rec_u)
{{
    memcpy(rec_xa + r * NXA, xa, sizeof(double) * NXA);
    memcpy(rec_meas + r * NM, meas, sizeof(double) * NM);
    memcpy(rec_state + r * NS, s, sizeof(double) * NS);
    memcpy(rec_cmd + r * NU, cmd, sizeof(double) * NU);
    memcpy(rec_applied + r * NU, held, sizeof(double) * NU);
    memcpy(rec_u + r * NU, u, sizeof(double) * NU);
}}

int {name}_sil_advance(double *xa, const double *u_cmd, int steps_per_sample, double h, const double *plant_params,
    double *u, double *work)
{{
    double *plant_w = work, *k = plant_w + {plant_sz_w}, *xa_dot = k + 4 * NXA;
    int j;
    if (plant(xa, u_cmd, plant_params, xa_dot, u, plant_w)) return {P}_SIL_PLANT_NONFINITE;
    for (j = 0; j < steps_per_sample; j++)
        if (rk23(xa, h, u_cmd, plant_params, k, xa_dot, plant_w)) return {P}_SIL_PLANT_NONFINITE;
    return 0;
}}

int {name}_sil_run(long n_samples, int steps_per_sample, int delay, long stride, const double *xa0,
    const double *state0, const double *references, const double *params, const double *plant_params,
    double *rec_xa, double *rec_meas, double *rec_state, double *rec_cmd, double *rec_applied, double *rec_u,
    long *failed, double *work)
{{
    double *step_w = work, *plant_w = step_w + {P}_WORK, *k = plant_w + {plant_sz_w};
    double *xa = k + 4 * NXA, *xa_dot = xa + NXA, *cmd = xa_dot + NXA, *u = cmd + NU;
    double *line = u + NU, *state = line + (delay + 1) * NU, *state_next = state + NS, *held_zero = state_next + NS;
    double *meas = held_zero + NU;
    const double period = 1.0 / {P}_RATE_HZ, h = period / steps_per_sample;
    long kk;
    int status, j;
    *failed = -1;
    memcpy(xa, xa0, sizeof(double) * NXA);
    if (state0 != 0) {{
        memcpy(state, state0, sizeof(double) * NS);
    }} else if ((status = {name}_initial_state(xa, state, step_w)) != USM_STEP_OK) {{
        *failed = 0;
        return status;
    }}
    memset(line, 0, sizeof(double) * (delay + 1) * NU);
    memset(held_zero, 0, sizeof(double) * NU);
    for (kk = 0; kk < n_samples; kk++) {{
        const double *held;
        status = {name}(xa, references + kk * {P}_N_REFERENCE, state, params, cmd, cmd + {m}, state_next, step_w);
        if (status != USM_STEP_OK) {{
            *failed = kk;
            return status;
        }}
        /* the delay line: slot kk mod (delay + 1) takes this command; the held one is delay samples old */
        memcpy(line + (kk % (delay + 1)) * NU, cmd, sizeof(double) * NU);
        held = kk >= delay ? line + ((kk - delay) % (delay + 1)) * NU : held_zero;
        if (kk % stride == 0) {{
            if (plant(xa, held, plant_params, xa_dot, u, plant_w)) {{
                *failed = kk;
                return {P}_SIL_PLANT_NONFINITE;
            }}
            record(kk / stride, xa, xa, state, cmd, held, u, rec_xa, rec_meas, rec_state, rec_cmd, rec_applied, rec_u);
        }}
        memcpy(meas, xa, sizeof(double) * NM);
        for (j = 0; j < steps_per_sample; j++) {{
            if (rk23(xa, h, held, plant_params, k, u, plant_w)) {{
                *failed = kk;
                return {P}_SIL_PLANT_NONFINITE;
            }}
        }}
        if (kk == n_samples - 1) {{
            if (plant(xa, held, plant_params, xa_dot, u, plant_w)) {{
                *failed = n_samples;
                return {P}_SIL_PLANT_NONFINITE;
            }}
            record(n_samples / stride, xa, meas, state, cmd, held, u, rec_xa, rec_meas, rec_state, rec_cmd,
                rec_applied, rec_u);
        }}
        memcpy(state, state_next, sizeof(double) * NS);
    }}
    return 0;
}}
"""
    return header, source


#: The records of a run, in the order of ``<step>_sil_run``'s arguments and of the SIL CSV's columns.
RECORDS = ("xa", "meas", "state", "cmd", "applied", "u")


def _main_source(name: str, sil: SilLayout) -> str:
    """``sil_main.c``: a run from an input file (:func:`write_sil_input`) to a CSV (:func:`read_sil_csv`)."""
    P = name.upper()
    return f"""/* The SIL program: `sil INPUT.bin OUT.csv` runs the sampled closed loop of {name}_sil.h and writes
 * its CSV. INPUT.bin (usm_dyn.codegen.sil.write_sil_input): little-endian doubles
 *   n_samples, steps_per_sample, delay, stride, xa0 (NXA), state0 (N_STATE), params (N_PARAMS),
 *   plant_params (N_PLANT_PARAMS), references (n_samples x N_REFERENCE).
 * OUT.csv: a header line, then per row (every stride samples, and the end): t [s], then the records of
 * {name}_sil_run (xa, meas, state, cmd, applied, u; {name}_sil.h), every number to 17 digits. */
#include <stdio.h>
#include <stdlib.h>

#include "{name}_sil.h"

#define NU ({P}_N_U_T + {P}_N_U_J)

static double *read_doubles(FILE *f, long count)
{{
    double *v = malloc(sizeof(double) * (count > 0 ? count : 1));
    if (v == 0 || (long)fread(v, sizeof(double), count, f) != count) {{
        free(v);
        return 0;
    }}
    return v;
}}

int main(int argc, char **argv)
{{
    static const char *names[6] = {{"xa", "meas", "state", "cmd", "applied", "u"}};
    const long sizes[6] = {{{P}_SIL_NXA, {P}_SIL_NM, {P}_N_STATE, NU, NU, NU}};
    FILE *in, *out;
    double head[4], *xa0, *state0, *params, *pp, *refs, *work, *rec[6];
    long n, stride, rows, r, failed;
    int steps, delay, i, j, status;
    if (argc != 3) {{
        fprintf(stderr, "usage: %s INPUT.bin OUT.csv\\n", argv[0]);
        return 2;
    }}
    in = fopen(argv[1], "rb");
    if (in == 0 || fread(head, sizeof(double), 4, in) != 4) {{
        fprintf(stderr, "%s: cannot read the run's header\\n", argv[1]);
        return 2;
    }}
    n = (long)head[0], steps = (int)head[1], delay = (int)head[2], stride = (long)head[3];
    if (n < 1 || steps < 1 || delay < 0 || stride < 1 || n % stride != 0) {{
        fprintf(stderr, "%s: expected n_samples >= 1 a multiple of stride >= 1, steps >= 1, delay >= 0\\n", argv[1]);
        return 2;
    }}
    xa0 = read_doubles(in, {P}_SIL_NXA);
    state0 = read_doubles(in, {P}_N_STATE);
    params = read_doubles(in, {P}_N_PARAMS);
    pp = read_doubles(in, {P}_SIL_N_PLANT_PARAMS);
    refs = read_doubles(in, n * {P}_N_REFERENCE);
    fclose(in);
    if (xa0 == 0 || state0 == 0 || params == 0 || pp == 0 || refs == 0) {{
        fprintf(stderr, "%s: shorter than its header says\\n", argv[1]);
        return 2;
    }}
    rows = n / stride + 1;
    for (i = 0; i < 6; i++) rec[i] = malloc(sizeof(double) * rows * sizes[i]);
    work = malloc(sizeof(double) * {P}_SIL_WORK(delay));
    status = {name}_sil_run(n, steps, delay, stride, xa0, state0, refs, params, pp, rec[0], rec[1], rec[2], rec[3],
        rec[4], rec[5], &failed, work);
    if (status != 0) {{
        fprintf(stderr, "the run stopped at sample %ld with status %d\\n", failed, status);
        rows = failed < 0 ? 0 : failed / stride + (failed % stride != 0);
    }}
    out = fopen(argv[2], "w");
    if (out == 0) {{
        fprintf(stderr, "cannot write %s\\n", argv[2]);
        return 2;
    }}
    fprintf(out, "t");
    for (i = 0; i < 6; i++)
        for (j = 0; j < sizes[i]; j++) fprintf(out, ",%s%d", names[i], j);
    fprintf(out, "\\n");
    for (r = 0; r < rows; r++) {{
        fprintf(out, "%.17g", (double)(r * stride) / {P}_RATE_HZ);
        for (i = 0; i < 6; i++)
            for (j = 0; j < sizes[i]; j++) fprintf(out, ",%.17g", rec[i][r * sizes[i] + j]);
        fprintf(out, "\\n");
    }}
    if (fclose(out) != 0) return 2;
    return status == 0 ? 0 : 1;
}}
"""


def write_sil_input(path, run: "SampledRun") -> Path:
    """The SIL program's input file of ``run`` (``sil_main.c`` says its layout), written atomically."""
    from usm_dyn.storage import write_atomic

    head = np.array([run.n_samples, run.steps, run.delay, run.stride], dtype="<f8")
    parts = [head, run.xa0, run.state0, run.params, run.plant_params, run.references.ravel()]
    data = b"".join(np.ascontiguousarray(p, dtype="<f8").tobytes() for p in parts)
    return write_atomic(path, lambda f: f.write(data))


def read_sil_csv(path) -> tuple[np.ndarray, dict]:
    """``(t, records)`` of a SIL CSV (``sil_main.c``): the rows' times [s] and the records by name
    (:data:`RECORDS`, one row each), as ``<step>_sil_run`` wrote them.

    Raises:
        ResultFileError: not a SIL CSV (its header or its numbers).
    """
    from usm_dyn.errors import ResultFileError

    path = Path(path)
    try:
        with path.open() as f:
            header = f.readline().strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ResultFileError(f"{path} is not a readable SIL CSV: {exc}") from exc
    if not header or header[0] != CSV_TIME or data.shape[1:] != (len(header),):
        raise ResultFileError(f"{path} is not a SIL CSV: expected a header 't,xa0,...' and as many columns per row")
    records = {}
    for name in RECORDS:
        cols = [i for i, h in enumerate(header) if h.rstrip("0123456789") == name]
        if not cols:
            raise ResultFileError(f"{path} is not a SIL CSV: it has no {name} columns")
        records[name] = data[:, cols]
    return data[:, 0], records


def _identity(step: ControllerStep) -> dict:
    """What a SIL library depends on (its cache key): the generators' sources, the plant's
    structure and values that are constants of the code, the loop's structure and rate."""
    from usm_dyn.codegen.build import identity
    from usm_dyn.controllers.loop.compiled import parameter_shapes

    loop = step.loop
    act = loop.actuators
    return {
        "sil": identity(loop.plant, "model"),
        "model_chain": [loop.controller.usm.chain.links, loop.controller.usm.chain.joint_axes],
        "controller": type(loop.controller).__name__,
        "law_parameter_shapes": parameter_shapes(loop.controller.parameters),
        "allocation": "qp" if step.qp else "pinv",
        "actuator_states": [act.n_thrusters * (act.spec.thrust_time_constant > 0), act.n_states],
        "rate_hz": step.rate,
        "quaternion_gain": loop.quaternion_gain,
        "ik": [loop.ik.method, loop.ik_at],
        "outer": None
        if loop.outer is None
        else [type(loop.outer).__name__, loop.outer.key, parameter_shapes(loop.outer.parameters())],
        "contact": None if loop.contact is None else [loop.contact.key, parameter_shapes(loop.contact.parameters())],
    }


def write_sil(step: ControllerStep, out_dir, measure: bool = False) -> dict:
    """Write the SIL folder of ``step`` (the module docstring) into ``out_dir``; returns its manifest.

    Args:
        step: A controller step whose robot is generated (:func:`~usm_dyn.controllers.loop.compiled.sil_unsupported`).
        out_dir: The folder (created if missing).
        measure: Measure the step's stack (:func:`~usm_dyn.codegen.embedded.write_controller`).
    """
    sil = SilLayout(step)
    out = Path(out_dir)
    manifest = write_controller(step, out, measure=measure)
    name = step_name(step)
    plant = plant_function(sil, name + "_plant")
    signals = signals_function(sil, name + "_signals")
    source, header = _c_function([plant, signals], name + "_plant")
    plant_sz_w = c_work_size(source, plant.name())
    work = work_sizes(manifest["sizes"]["work"], plant_sz_w, sil)
    sil_h, sil_c = _driver(name, sil, plant, plant_sz_w, work)
    # the actuators are the simulated robot's too (the step reads their limits only with the QP)
    actuators = "" if step.qp else f" --actuators {step.loop.actuators.name}"
    command = manifest["command"].replace(" --out", f"{actuators} --sil --out", 1)
    files = {
        name + "_plant.c": _banner(name + "_plant.c", command) + source,
        name + "_plant.h": _banner(name + "_plant.h", command) + header,
        name + "_sil.h": _banner(name + "_sil.h", command) + sil_h,
        name + "_sil.c": _banner(name + "_sil.c", command) + sil_c,
        "sil_main.c": _banner("sil_main.c", command) + _main_source(name, sil),
    }
    for rel, text in files.items():
        write_text_atomic(out / rel, text)
    manifest["files"].update({rel: hashlib.sha256(text.encode()).hexdigest() for rel, text in files.items()})
    manifest["sil"] = {
        "c_sources": [*manifest["c_sources"], name + "_plant.c", name + "_sil.c"],
        "program": "sil_main.c",
        "run": name + "_sil_run",
        "signals": signals.name(),
        "n_x": sil.n_x,
        "n_meas": sil.n_meas,
        "n_xa": sil.n_xa,
        "plant_layout": [e.__dict__ for e in sil.plant_layout],
        "plant_sz_w": plant_sz_w,
        "work": work,
        "status": {k: v for k, (v, _) in SIL_STATUS.items()},
        "functions": [signature(plant, plant_sz_w), signature(signals, c_work_size(source, signals.name()))],
    }
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


def build(folder, opt: str = "-O2") -> tuple[Path, Path]:
    """Compile a folder :func:`write_sil` wrote, once: its shared library ``libusm.so`` (what
    :class:`SilLibrary` loads) and its SIL program ``sil`` (``sil_main.c``), both in the folder."""
    folder = Path(folder)
    m = json.loads((folder / "manifest.json").read_text())
    sources = {**m, "c_sources": [*m["sil"]["c_sources"], m["sil"]["program"]]}
    library, program = folder / "libusm.so", folder / "sil"
    with tempfile.TemporaryDirectory() as tmp:
        objects = compile_objects(folder, sources, "host", Path(tmp), ("-fPIC", opt))
        links = (
            ["-shared", *map(str, objects[:-1]), "-o", str(library)],  # the program's main last
            [*map(str, objects), "-o", str(program)],
        )
        for args in links:
            done = subprocess.run([*compiler(), *args, "-lm"], capture_output=True, text=True)
            if done.returncode != 0:
                raise CodegenError(f"linking {args[-1]} failed: {done.stderr.strip()[-2000:]}")
    return library, program


def _build_into(step: ControllerStep, key: str, folder: Path) -> None:
    """A cache entry (:func:`ensure_library`): the SIL folder, its library and its program."""
    manifest = write_sil(step, folder)
    build(folder, _opt())
    manifest.update(cache_key=key, functions=manifest["sil"]["functions"], identity=_identity(step))
    write_text_atomic(folder / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def _opt() -> str:
    """The optimisation level of the cached SIL libraries (``$USM_DYN_OPT`` as for every group, else -O2)."""
    return next(f for f in cflags("sil") if f.startswith("-O"))


def cache_key(step: ControllerStep) -> str:
    """The cache entry's name of ``step``'s SIL library: :func:`_identity`, this module's
    and the generators' sources."""
    sources = hashlib.sha256()
    for path in (*generator_sources(), Path(__file__)):  # the driver's C is written here
        sources.update(path.read_bytes())
    ident = {**_identity(step), "sources": sources.hexdigest(), "version": __version__, "opt": _opt()}
    return "sil-" + hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]


def cached_sil(step: ControllerStep, cache_dir=None, progress: bool = False) -> "SilLibrary":
    """The :class:`SilLibrary` of ``step`` from the codegen cache, generated and compiled on a miss."""
    import sys
    import time

    root = Path(cache_dir) if cache_dir is not None else cache_root()
    key = cache_key(step)
    if progress and not (root / key / "libusm.so").exists():
        print(f"compiling the sampled loop {step_name(step)} (its first use; cached afterwards) ...", file=sys.stderr)
    start = time.perf_counter()
    built = ensure_library(root, key, lambda folder: _build_into(step, key, folder))
    if progress and built.built:
        print(f"compiled {step_name(step)} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return SilLibrary(built.path.parent, library=built.path)


class SilLibrary:
    """The SIL loop of a folder :func:`write_sil` wrote, compiled for the host and called through ctypes.

    Args:
        folder: The folder.
        library: Its compiled shared library (default: compiled now, :func:`build`).
    """

    def __init__(self, folder, library: Path | None = None):
        self.folder = Path(folder)
        self.manifest = json.loads((self.folder / "manifest.json").read_text())
        m = self.manifest
        if library is None:
            library, _ = build(self.folder)
        self.library = Path(library)
        self._lib = ctypes.CDLL(str(self.library))
        self._run = getattr(self._lib, m["sil"]["run"])
        self._run.restype = ctypes.c_int
        self._run.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_int, ctypes.c_long] + [ctypes.c_void_p] * 12
        self._signals = None
        self._advance = getattr(self._lib, m["sil"]["run"].replace("_run", "_advance"))
        self._advance.restype = ctypes.c_int
        self._advance.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_double] + [
            ctypes.c_void_p
        ] * 3
        self._advance_work = np.zeros(m["sil"]["work"]["advance"])

    def advance(self, xa: np.ndarray, u_cmd: np.ndarray, steps: int, h: float, plant_params: np.ndarray):
        """One period of the plant in C (``<step>_sil_advance``): ``(status, u)``, ``xa`` (float64,
        contiguous) advanced in place, ``u`` what the robot receives at the period's start."""
        u = np.zeros(self.sizes["n_u_T"] + self.sizes["n_u_J"])
        cmd = np.ascontiguousarray(u_cmd, dtype=np.float64)
        pp = np.ascontiguousarray(plant_params, dtype=np.float64)

        def ptr(a):
            return a.ctypes.data_as(ctypes.c_void_p)

        status = self._advance(ptr(xa), ptr(cmd), int(steps), float(h), ptr(pp), ptr(u), ptr(self._advance_work))
        return status, u

    @property
    def sizes(self) -> dict:
        s = self.manifest["sizes"]
        sil = self.manifest["sil"]
        return {**s, "n_x": sil["n_x"], "n_meas": sil["n_meas"], "n_xa": sil["n_xa"]}

    def work_size(self, delay: int) -> int:
        """The reals of work of a run with ``delay`` samples of delay (:func:`work_sizes`)."""
        w = self.manifest["sil"]["work"]
        return w["run"] + delay * w["run_per_delay"]

    def run(
        self,
        n_samples: int,
        steps_per_sample: int,
        delay: int,
        stride: int,
        xa0,
        state0,
        references,
        params,
        plant_params,
    ):
        """The C run: ``(status, failed_sample, records)`` with the records by name
        (``xa``, ``meas``, ``state``, ``cmd``, ``applied``, ``u``; rows as ``<step>_sil.h`` says)."""
        s = self.sizes
        if n_samples < 1 or stride < 1 or n_samples % stride or steps_per_sample < 1 or delay < 0:
            raise ParameterError(
                f"SIL run: expected n_samples >= 1 a multiple of stride >= 1, steps >= 1, delay >= 0; got "
                f"{n_samples}, {stride}, {steps_per_sample}, {delay}"
            )
        rows = n_samples // stride + 1
        nu = s["n_u_T"] + s["n_u_J"]

        def vec(v, size, what):
            a = np.ascontiguousarray(v, dtype=np.float64).ravel()
            if a.size != size:
                raise ParameterError(f"SIL run: {what}: expected {size} numbers, got {a.size}")
            return a

        inputs = [
            vec(xa0, s["n_xa"], "xa0"),
            None if state0 is None else vec(state0, s["n_state"], "state0"),
            vec(references, n_samples * s["n_reference"], "references"),
            vec(params, s["n_params"], "params"),
            vec(plant_params, sum(e["rows"] * e["cols"] for e in self.manifest["sil"]["plant_layout"]), "plant_params"),
        ]
        widths = {"xa": s["n_xa"], "meas": s["n_meas"], "state": s["n_state"], "cmd": nu, "applied": nu, "u": nu}
        records = {k: np.full((rows, w), np.nan) for k, w in widths.items()}
        failed = ctypes.c_long(-1)
        work = np.zeros(self.work_size(delay))

        def ptr(a):
            return None if a is None else a.ctypes.data_as(ctypes.c_void_p)

        status = self._run(
            n_samples,
            steps_per_sample,
            delay,
            stride,
            *map(ptr, inputs),
            *map(ptr, records.values()),
            ctypes.byref(failed),
            ptr(work),
        )
        return status, failed.value, records

    def signals(self, xa_row, applied, measurement, reference, state, params, plant_params) -> dict:
        """The recorded signals of rows (each argument one row per output time), by name, in one
        call of the generated ``<step>_signals`` over every row (casadi's ``map``, in C)."""
        n = len(xa_row)
        if self._signals is None:
            f = ca.external(self.manifest["sil"]["signals"], str(self.library))
            self._signals = f
        f = self._signals.map(n, "serial")
        args = [np.asarray(a, dtype=float).T for a in (xa_row, applied, measurement, reference, state)]
        args += [np.tile(np.asarray(v, dtype=float)[:, None], (1, n)) for v in (params, plant_params)]
        out = f(*args)
        names = self._signals.name_out()
        shapes = [(self._signals.size1_out(i), self._signals.size2_out(i)) for i in range(len(names))]
        result = {}
        for i, name in enumerate(names):
            v = np.array(out[i] if isinstance(out, (list, tuple)) else out)
            rows_, cols_ = shapes[i]
            if cols_ == 1:
                result[name] = v.T if rows_ > 1 else v.ravel()
            else:  # a matrix per row, mapped side by side: (rows, cols * n)
                result[name] = v.reshape(rows_, n, cols_).transpose(1, 0, 2)
        return result


def steps_per_sample(rate: float, fixed_step: float) -> int | None:
    """The whole number of fixed steps [s] in a sample period at ``rate`` [Hz] (to 1e-9), else None."""
    n = 1.0 / (rate * fixed_step)
    return int(round(n)) if round(n) >= 1 and abs(n - round(n)) < 1e-9 else None


@dataclass(frozen=True, eq=False)
class SampledRun:
    """The inputs of one sampled run of a step's loop, packed as ``<step>_sil_run`` takes them.

    Attributes:
        step: The controller step; ``sil``: its robot's layout.
        t_final: Duration [s]; ``dt_out``: output spacing [s].
        n_samples, stride, steps, delay: Samples, samples per output row, plant steps per sample,
            samples of delay.
        xa0, state0: The plant's and actuators' initial state; the controller's.
        references, params, plant_params: Packed, one row of references per sample.
    """

    step: ControllerStep
    sil: SilLayout
    t_final: float
    dt_out: float
    n_samples: int
    stride: int
    steps: int
    delay: int
    xa0: np.ndarray
    state0: np.ndarray
    references: np.ndarray
    params: np.ndarray
    plant_params: np.ndarray

    @classmethod
    def of(cls, loop, x0, t_final: float, fixed_step: float, dt_out: float) -> "SampledRun":
        """The run of ``loop`` from the plant state ``x0``: ``t_final`` and ``dt_out`` [s]
        whole numbers of samples, the period a whole number of ``fixed_step`` [s]."""
        step = ControllerStep(loop)
        rate = step.rate
        n_samples, stride = int(round(t_final * rate)), int(round(dt_out * rate))
        steps = steps_per_sample(rate, fixed_step)
        if (
            abs(n_samples - t_final * rate) > 1e-9 * max(1.0, t_final * rate)
            or stride < 1
            or abs(stride - dt_out * rate) > 1e-9
            or steps is None
            or n_samples % stride
        ):
            raise ParameterError(
                f"the compiled sampled loop needs t_final, dt_out and the period whole numbers of samples and of "
                f"fixed steps: t_final {t_final:g} s, dt_out {dt_out:g} s, {rate:g} Hz, fixed_step {fixed_step:g} s"
            )
        sil = SilLayout(step)
        z0 = loop.initial_state(x0)
        xa0 = sil.robot_state(z0)
        times = np.arange(n_samples) / rate
        return cls(
            step,
            sil,
            float(t_final),
            float(dt_out),
            n_samples,
            stride,
            steps,
            loop.delay_samples,
            xa0,
            z0[loop.layout.controller],
            _references(step, times),
            step.packed_parameters(),
            sil.packed_plant_parameters(),
        )

    @property
    def fixed_step(self) -> float:
        return 1.0 / (self.step.rate * self.steps)

    def result(self, lib: "SilLibrary", status: int, failed: int, rec: dict):
        """``(t, x, signals, nfev, failure)`` of the run's records (``<step>_sil.h``), see :func:`native_run`."""
        from usm_dyn.controllers.loop.allocation import achieved_force
        from usm_dyn.simulation.integrators import output_times

        loop, sil, rate = self.step.loop, self.sil, self.step.rate
        rows = self.n_samples // self.stride + 1
        failure = None
        if status != 0:
            rows = max(0, -(-failed // self.stride)) if failed >= 0 else 0
            failure = (failed / rate, status_text(status))
        t = output_times(self.t_final, self.dt_out)[:rows]
        rec = {k: v[:rows] for k, v in rec.items()}
        x = rec["xa"][:, : sil.n_x].copy()
        p = loop.plant.layout.p
        x[:, p] /= np.linalg.norm(x[:, p], axis=1, keepdims=True)
        nfev = 3 * self.steps * (failed if failure else self.n_samples)
        if not rows:
            return t, x, {}, nfev, failure
        sample_rows = np.minimum(np.arange(rows) * self.stride, self.n_samples - 1)
        sig = lib.signals(
            rec["xa"],
            rec["applied"],
            rec["meas"],
            self.references[sample_rows],
            rec["state"],
            self.params,
            self.plant_params,
        )
        m = loop.plant.n_thrusters
        B = sig.pop("B")
        act = loop.actuators
        u_T, u_J = rec["cmd"][:, :m], rec["cmd"][:, m:]
        # As the Python allocation records: tau_c = [tau_c,b; the joints' command], the achieved
        # force of the commands within the limits, the slack, the active limits (ThrustAllocation).
        sig["tau_c"] = np.concatenate([sig["tau_c"][:, :6], u_J], axis=1)
        clipped = act.clip(u_T, u_J) if act.limited else (u_T, u_J)
        achieved = np.stack([achieved_force(B[k], clipped[0][k], clipped[1][k]) for k in range(rows)])
        sv = np.linalg.svd(B[:, :6, :], compute_uv=False)
        sig.update(
            u_T=rec["u"][:, :m],
            u_J=rec["u"][:, m:],
            u_T_cmd=rec["applied"][:, :m],
            u_J_cmd=rec["applied"][:, m:],
            tau_achieved=achieved,
            allocation_slack=achieved[:, :6] - sig["tau_c"][:, :6],
            saturated=act.saturated(u_T, u_J) if act.limited else np.zeros((rows, m + u_J.shape[1]), bool),
            cond_B_b=np.where(sv[:, -1] > 0, sv[:, 0] / np.where(sv[:, -1] > 0, sv[:, -1], 1.0), np.inf),
        )
        return t, x, sig, nfev, failure


def native_run(loop, x0, t_final: float, fixed_step: float, dt_out: float, cache_dir=None, progress: bool = False):
    """A sampled run of ``loop`` in C (the compiled backend's sampled loop), through ctypes.

    Args:
        loop: A :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop` with sampled control whose robot
            is generated (:func:`~usm_dyn.controllers.loop.compiled.sil_unsupported`).
        x0: The plant's initial state.
        t_final: Duration [s], a whole number of samples.
        fixed_step: The plant's fixed step [s], a whole fraction of the period.
        dt_out: Output spacing [s], a whole number of samples.
        cache_dir: The codegen cache (default the user's).
        progress: Say on standard error when the library is compiled.

    Returns:
        ``(t, x, signals, nfev, wall_time_s, failure)``: the output times [s], the
        plant's states (unit quaternions), the recorded signals but ``power`` and
        ``energy``, the plant's evaluations, the run's wall time and, when a
        step or the plant failed, ``(t_failed, status)`` (the outputs then end before it).
    """
    import time

    run = SampledRun.of(loop, x0, t_final, fixed_step, dt_out)
    lib = cached_sil(run.step, cache_dir, progress)
    wall = time.perf_counter()
    status, failed, rec = lib.run(
        run.n_samples,
        run.steps,
        run.delay,
        run.stride,
        run.xa0,
        run.state0,
        run.references,
        run.params,
        run.plant_params,
    )
    wall = time.perf_counter() - wall
    t, x, sig, nfev, failure = run.result(lib, status, failed, rec)
    return t, x, sig, nfev, wall, failure


def _references(step: ControllerStep, times) -> np.ndarray:
    """The packed references at ``times`` [s]: evaluated once per value of a piecewise-constant
    reference between its breakpoints, else at every time."""
    ref = step.loop.reference
    if not getattr(ref, "piecewise_constant", False):
        return np.stack([step.reference(t) for t in times])
    edges = np.array(sorted({0.0, *ref.breakpoints}))
    which = np.searchsorted(edges, times + 1e-12, side="right") - 1
    values = np.stack([step.reference(max(e, 0.0)) for e in edges])
    return values[which]


def program_run(run: SampledRun, program, folder, timeout: float = 3600.0) -> tuple[int, int, dict]:
    """Run the SIL program ``program`` (:func:`build_program`) on ``run`` in ``folder`` (its
    ``input.bin`` and ``run.csv``): ``(status, failed_sample, records)`` as :meth:`SilLibrary.run`."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_sil_input(folder / "input.bin", run)
    csv = folder / "run.csv"
    done = subprocess.run(
        [str(program), str(folder / "input.bin"), str(csv)], capture_output=True, text=True, timeout=timeout
    )
    if done.returncode not in (0, 1):
        raise CodegenError(f"the SIL program failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    _, records = read_sil_csv(csv)
    status, failed = 0, -1
    if done.returncode == 1:  # "the run stopped at sample K with status S"
        words = done.stderr.split()
        failed, status = int(words[words.index("sample") + 1]), int(words[words.index("status") + 1])
    rows = run.n_samples // run.stride + 1
    full = {k: np.full((rows, v.shape[1]), np.nan) for k, v in records.items()}
    for k, v in records.items():
        full[k][: len(v)] = v
    return status, failed, full

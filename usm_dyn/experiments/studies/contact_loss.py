"""The measurements of ``docs/contact-loss.md`` (spec §12): thesis-valve on a grasp that can be lost.

Every run is 100 s of thesis-valve on the compiled backend with ideal actuators:

- IC and FC on the thesis's ideal grasp (the reference) and on spec §12's
  realistic one (:class:`~usm_dyn.plant.grasp.Grasp`), which must reproduce it;
- the stuck valve on the realistic grasp, whose moment the grip's slip bounds;
- the gripper fault at 40 s, which opens the grip whatever the controller does;
- the current gust of 0.6 m/s along inertial -x from 40 s to 46 s, unknown to the controller;
- the sensor's noise of 0.5 N, N m, without a disturbance and with the fault.

On the realistic grasp IC and FC run with spec §12's supervisor
(:mod:`~usm_dyn.controllers.interaction.supervisor`); ``_bare`` runs the fault without it.
For each: the final valve angle, the peak moment on the valve, the largest thrust (before 40 s,
and while the grip is open), the handle's largest offset (overall and while open), the time
slipping, when the grip opened and closed, what the supervisor detected and when, and the wall
time; and a figure of the grip's and the supervisor's states, the valve's angle against the
end-effector's roll, the measured against the true and the expected moment, and the largest thrust.

``python -m usm_dyn.experiments.studies.contact_loss [--out docs/contact-loss.md] [--only NAME ...]``
writes the page and its figures (``docs/contact-loss/``); a run not made is
kept from the page's JSON sidecar. About 20 min on 2 cores (the runs with noise take minutes each).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from usm_dyn.storage import write_text_atomic

OUT = Path("docs/contact-loss.md")

#: The runs: name -> (controller, thesis_valve's options).
CASES: dict[str, tuple[str, dict]] = {
    "ic_ideal": ("ic", {"grasp": "ideal"}),
    "fc_ideal": ("fc", {"grasp": "ideal"}),
    "ic": ("ic", {"grasp": "realistic"}),
    "fc": ("fc", {"grasp": "realistic"}),
    "ic_stuck": ("ic", {"grasp": "realistic", "stuck": True}),
    "fc_stuck": ("fc", {"grasp": "realistic", "stuck": True}),
    "ic_fault": ("ic", {"grasp": "realistic", "grip_fault": True}),
    "fc_fault": ("fc", {"grasp": "realistic", "grip_fault": True}),
    "ic_gust": ("ic", {"grasp": "realistic", "gust": True}),
    "fc_gust": ("fc", {"grasp": "realistic", "gust": True}),
    "ic_noise": ("ic", {"grasp": "realistic", "sensor_noise": 0.5}),
    "fc_noise": ("fc", {"grasp": "realistic", "sensor_noise": 0.5}),
    "fc_noise_all": ("fc", {"grasp": "realistic", "sensor_noise": 0.5, "fc_channels": "all"}),
    "fc_ideal_noise": ("fc", {"grasp": "ideal", "sensor_noise": 0.5, "fc_channels": "contact"}),
    "ic_fault_noise": ("ic", {"grasp": "realistic", "grip_fault": True, "sensor_noise": 0.5}),
    "fc_fault_noise": ("fc", {"grasp": "realistic", "grip_fault": True, "sensor_noise": 0.5}),
    "fc_noise_bare": ("fc", {"grasp": "realistic", "sensor_noise": 0.5, "supervised": False}),
    "ic_fault_bare": ("ic", {"grasp": "realistic", "grip_fault": True, "supervised": False}),
    "fc_fault_bare": ("fc", {"grasp": "realistic", "grip_fault": True, "supervised": False}),
}

#: Spec §12's targets for the fault: the loss detected within [s], the end-effector within [m] of
#: the handle and the thrust within [times the largest before the fault] while open, re-engaged before [s].
DETECTION_S, HOLD_DISTANCE_M, THRUST_RATIO, REGRASP_BY_S = 0.2, 0.05, 2.0, 60.0


def row(name: str, controller: str, options: dict, result, wall_s: float) -> dict:
    """The table's row of one run (see the module docstring)."""
    from usm_dyn.experiments.metrics import valve_metrics
    from usm_dyn.plant.grasp import FAULT_TIME, GRIP_SLIPPING

    S, t = result.signals, result.t
    m = valve_metrics(controller, result)
    u_T = np.abs(S["u_T"]).max(axis=1)
    realistic = options.get("grasp") == "realistic"
    contact = result.meta["contact"][0] if realistic else {}
    openings, closings = contact.get("openings", []), contact.get("closings", [])
    dt = float(np.diff(t).mean())
    # while open: from the first opening to the first closing after it (or the end)
    t_open = openings[0] if openings else None
    t_close = next((c for c in closings if t_open is not None and c > t_open), t[-1]) if t_open is not None else None
    window = (t >= t_open) & (t <= t_close) if t_open is not None else np.zeros(t.size, bool)
    detections = result.meta.get("supervisor", {}).get("detections", [])
    return {
        "name": name,
        "controller": controller,
        "options": options,
        "supervised": bool(result.meta.get("supervised")),
        "final_valve_angle_rad": m.final_valve_angle_rad,
        "peak_moment_Nm": m.peak_moment_Nm,
        "max_abs_u_T_N": float(u_T.max()),
        "max_abs_u_T_before_fault_N": float(u_T[t < FAULT_TIME].max()),
        "max_abs_u_T_while_open_N": float(u_T[window].max()) if window.any() else None,
        "max_grip_offset_m": float(S["grip_offset"].max()) if realistic else None,
        "max_grip_offset_while_open_m": float(S["grip_offset"][window].max()) if window.any() else None,
        "slipping_s": float(np.sum(S["grip_state"] == GRIP_SLIPPING) * dt) if realistic else None,
        "final_relative_roll_rad": float(abs(S["eta_ee"][-1, 3] - S["valve_angle"][-1])),
        "final_ee_distance_m": float(np.linalg.norm(S["eta_ee"][-1, :3])),
        "openings_s": openings,
        "closings_s": closings,
        "detections": [[float(d[0]), d[1]] for d in detections],
        "wall_s": wall_s,
        "integration_wall_s": float(result.meta.get("wall_time_s", float("nan"))),
    }


def figure(name: str, result, out_dir: Path) -> Path:
    """The run's figure: grip state, valve angle against the end-effector's roll, the moments, the thrust."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    S, t = result.signals, result.t
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    from usm_dyn.controllers.interaction.supervisor import MODE_NAMES

    if "grip_state" in S:
        axes[0].step(t, S["grip_state"], where="post", label="grip: open, engaged, slipping")
    if "contact_mode" in S:
        axes[0].step(t, S["contact_mode"], ":", where="post", label="supervisor: " + ", ".join(MODE_NAMES.values()))
    axes[0].set_yticks(range(5))
    axes[0].set_ylabel("state")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize="small")
    axes[1].plot(t, S["valve_angle"], label="valve")
    axes[1].plot(t, S["eta_ee"][:, 3], "--", label="end-effector roll")
    axes[1].set_ylabel("angle [rad]")
    axes[1].legend(fontsize="small")
    axes[2].plot(t, S["h_ee"][:, 3], label="true")
    axes[2].plot(t, S["h_ee_m"][:, 3], "--", label="measured")
    if "h_ee_expected" in S:
        axes[2].plot(t, S["h_ee_expected"][:, 3], "-.", label="expected (supervisor)")
    if "h_ee_d" in S:
        axes[2].plot(t, S["h_ee_d"][:, 3], ":", label="commanded")
    axes[2].set_ylabel("moment [N m]")
    axes[2].legend(fontsize="small")
    axes[3].plot(t, np.abs(S["u_T"]).max(axis=1))
    axes[3].set_ylabel("max |u_T| [N]")
    axes[3].set_xlabel("t [s]")
    fig.suptitle(name)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path


def measure(names, figures: Path, log=print) -> dict[str, dict]:
    """Run the cases ``names`` (100 s each, compiled), their rows by name; the figures into ``figures``."""
    from usm_dyn.experiments.thesis_valve import ValveTask, thesis_valve

    rows = {}
    for name in names:
        controller, options = CASES[name]
        start = time.perf_counter()
        kwargs = dict(options)
        task = ValveTask(fc_channels=kwargs.pop("fc_channels", None))
        try:
            result = thesis_valve(controller, backend="compiled", dt_out=0.02, task=task, **kwargs)
        except Exception as exc:  # noqa: BLE001 - a run that fails is a row that says why
            # the error's first clause: where it stopped (the rest names the state beyond its scale)
            error = str(exc).split(" (its last accepted step)")[0].split("\n")[0]
            rows[name] = {"name": name, "controller": controller, "options": options, "error": error}
            log(f"{name}: {rows[name]['error']}")
            continue
        rows[name] = row(name, controller, options, result, time.perf_counter() - start)
        figure(name, result, figures)
        log(f"{name}: valve {rows[name]['final_valve_angle_rad']:.4f} rad, {rows[name]['wall_s']:.0f} s")
    return rows


def _cell(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _times(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values) or "-"


def _detections(r: dict) -> str:
    d = r.get("detections") or []
    shown = ", ".join(f"{name} {t:.2f}" for t, name in d[:6])
    return (shown + (f" (+{len(d) - 6})" if len(d) > 6 else "")) or "-"


def table(rows: dict[str, dict]) -> list[str]:
    lines = [
        "| run | final valve angle [rad] | peak moment [N m] | max \\|u_T\\| [N] | before 40 s [N] | "
        "while open [N] | max handle offset [m] | slipping [s] | opened at [s] | closed at [s] | "
        "supervisor [s] | wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---|---|---:|",
    ]
    for name in CASES:
        r = rows.get(name)
        if r is None:
            continue
        if "error" in r:
            lines.append(f"| {name} | {r['error']} ||||||||||")
            continue
        lines.append(
            f"| {name} | {r['final_valve_angle_rad']:.4f} | {r['peak_moment_Nm']:.2f} | {r['max_abs_u_T_N']:.2f} | "
            f"{r['max_abs_u_T_before_fault_N']:.2f} | {_cell(r.get('max_abs_u_T_while_open_N'), '.2f')} | "
            f"{_cell(r['max_grip_offset_m'], '.4f')} | {_cell(r['slipping_s'], '.2f')} | {_times(r['openings_s'])} | "
            f"{_times(r['closings_s'])} | {_detections(r) if r.get('supervised') else 'none'} | "
            f"{r.get('integration_wall_s', r['wall_s']):.1f} |"
        )
    return lines


def _verdict(ok: bool) -> str:
    return "meets" if ok else "misses"


def findings(rows: dict[str, dict]) -> list[str]:
    """What the table says against spec §12's targets, computed from the rows."""
    from usm_dyn.plant.grasp import FAULT_TIME

    out = []

    def ok(name):
        return name in rows and "error" not in rows[name]

    for c in ("ic", "fc"):
        if ok(c) and ok(f"{c}_ideal"):
            r, ref = rows[c], rows[f"{c}_ideal"]
            d_angle = r["final_valve_angle_rad"] - ref["final_valve_angle_rad"]
            d_peak = r["peak_moment_Nm"] / ref["peak_moment_Nm"] - 1
            verdict = "within" if abs(d_angle) <= 0.01 and abs(d_peak) <= 0.10 else "outside"
            out.append(
                f"- {c.upper()} on the realistic grasp ends {d_angle:+.4f} rad from the ideal grasp's final angle and "
                f"its peak moment is {100 * d_peak:+.1f} % of the ideal's: {verdict} spec §12's 0.01 rad and 10 %; "
                f"the supervisor detects {len(r['detections'])} event(s)."
            )
    for c in ("ic", "fc"):
        name = f"{c}_stuck"
        if ok(name):
            r = rows[name]
            slips = [t for t, mode in r["detections"] if mode in ("slipping", "abandoned")]
            detected = (
                f"the supervisor detects the slip at {_times(slips)} s and "
                + ("abandons the task" if any(m == "abandoned" for _, m in r["detections"]) else "resumes")
                if slips
                else "no slip is detected"
            )
            out.append(
                f"- {c.upper()} on the stuck valve: the moment on the valve peaks at {r['peak_moment_Nm']:.2f} N m "
                f"(the grip's slip bounds it at 10 N m), slipping for {r['slipping_s']:.1f} s; {detected}."
            )
    for name in ("ic_fault", "fc_fault", "ic_fault_noise", "fc_fault_noise", "ic_fault_bare", "fc_fault_bare"):
        c = name[:2]
        if not ok(name):
            if name in rows:
                out.append(f"- `{name}`: {rows[name]['error']}.")
            continue
        r = rows[name]
        ratio = (r["max_abs_u_T_while_open_N"] or 0.0) / max(r["max_abs_u_T_before_fault_N"], 1e-12)
        lost = [t for t, mode in r["detections"] if mode == "lost" and t >= FAULT_TIME]
        delay = lost[0] - r["openings_s"][0] if lost and r["openings_s"] else None
        closed = [t for t in r["closings_s"] if t > FAULT_TIME]
        angle = r["final_valve_angle_rad"]
        angle_ok = abs(angle - np.pi / 4) <= 0.02 if c == "ic" else 0.80 <= angle <= 0.90
        target = "within 0.02 rad of pi/4" if c == "ic" else "between 0.80 and 0.90 rad"
        checks = [
            f"loss detected {'after %.3f s' % delay if delay is not None else 'never'} "
            f"({_verdict(delay is not None and delay <= DETECTION_S)} {DETECTION_S:g} s)",
            f"the handle within {r['max_grip_offset_while_open_m']:.4f} m while open "
            f"({_verdict(r['max_grip_offset_while_open_m'] <= HOLD_DISTANCE_M)} {HOLD_DISTANCE_M:g} m)",
            f"the largest thrust while open {ratio:.2f} times the largest before the fault "
            f"({_verdict(ratio <= THRUST_RATIO)} {THRUST_RATIO:g})",
            f"re-engaged at {_times(closed)} s ({_verdict(bool(closed) and closed[0] < REGRASP_BY_S)} "
            f"{REGRASP_BY_S:g} s)",
            f"the valve ends at {angle:.4f} rad ({_verdict(angle_ok)} {target})",
        ]
        who = f"{c.upper()} with the gripper fault" + (
            ", without the supervisor" if not r["supervised"] else (", sensor noise 0.5" if "noise" in name else "")
        )
        out.append(f"- {who}: " + "; ".join(checks) + ".")
    for c in ("ic", "fc"):
        name = f"{c}_gust"
        if ok(name):
            r = rows[name]
            ratio = r["max_abs_u_T_N"] / max(r["max_abs_u_T_before_fault_N"], 1e-12)
            lost = f"the grip opens at {_times(r['openings_s'])} s" if r["openings_s"] else "the grip holds"
            out.append(
                f"- {c.upper()} in the gust: no divergence, {lost} (the handle's offset reaches "
                f"{r['max_grip_offset_m']:.4f} m); the supervisor detects {len(r['detections'])} event(s); the "
                f"largest thrust is {ratio:.1f} times the largest before it; the valve ends at "
                f"{r['final_valve_angle_rad']:.4f} rad."
            )
        elif name in rows:
            out.append(f"- {c.upper()} in the gust: {rows[name]['error']}.")
    for c in ("ic", "fc"):
        name = f"{c}_noise"
        if ok(name):
            r = rows[name]
            lost = [t for t, mode in r["detections"] if mode == "lost"]
            slips = [t for t, mode in r["detections"] if mode == "slipping"]
            text = (
                f"- {c.upper()} with sensor noise 0.5 N, N m and no disturbance: "
                + (f"{len(lost)} loss detection(s) at {_times(lost)} s" if lost else "no loss detected in 100 s")
                + (f", {len(slips)} slip detection(s) from {slips[0]:.2f} s" if slips else ", no slip detected")
                + f" (the true moment peaks at {r['peak_moment_Nm']:.2f} N m, the largest thrust is "
                f"{r['max_abs_u_T_N']:.1f} N); the valve ends at {r['final_valve_angle_rad']:.4f} rad."
            )
            six = rows.get(f"{name}_all")
            if six is not None and "error" not in six:
                text += (
                    f" With the force law in all six channels (`{name}_all`, spec §6's) the "
                    + (
                        f"supervisor detects {len(six['detections'])} event(s) from {six['detections'][0][0]:.2f} s"
                        if six["detections"]
                        else "supervisor detects nothing"
                    )
                    + f", the largest thrust is {six['max_abs_u_T_N']:.1f} N and the valve ends at "
                    f"{six['final_valve_angle_rad']:.4f} rad: the free rotations integrate the noise."
                )
            bare = rows.get(f"{name}_bare")
            if bare is not None and "error" in bare:
                text += f" Without the supervisor (`{name}_bare`): {bare['error']}."
            elif bare is not None:
                text += (
                    f" Without the supervisor (`{name}_bare`) the true moment peaks at "
                    f"{bare['peak_moment_Nm']:.2f} N m, the largest thrust is {bare['max_abs_u_T_N']:.1f} N and "
                    f"the valve ends at {bare['final_valve_angle_rad']:.4f} rad."
                )
            out.append(text)
    if ok("fc_ideal_noise"):
        r = rows["fc_ideal_noise"]
        out.append(
            f"- FC with sensor noise on the thesis's ideal grasp, the force law where the contact pushes back: the "
            f"valve ends at {r['final_valve_angle_rad']:.4f} rad, but the largest thrust is {r['max_abs_u_T_N']:.1f} N "
            f"and the end-effector ends {r['final_ee_distance_m']:.2f} m from the valve: the wall pushes only when "
            "touched, so off it the force channel along its normal integrates the noise too."
        )
    walls = [r.get("integration_wall_s", r["wall_s"]) for r in rows.values() if "error" not in r]
    if walls:
        out.append(
            f"- Wall time of a run's integration on the compiled backend: {min(walls):.1f} to {max(walls):.1f} s "
            f"(spec §12's target: under 10 s a run; compilation excluded, it is cached)."
        )
    return out or ["- No run has been made yet."]


def report(data: dict) -> str:
    rows = data["rows"]
    figures = "\n".join(f"![{n}](contact-loss/{n}.png)" for n in CASES if n in rows and "error" not in rows[n])
    return "\n".join(
        [
            "# Contact that can be lost: the realistic grasp (spec §12)",
            "",
            f"Made by `python -m usm_dyn.experiments.studies.contact_loss` ({data['machine']}; {data['date']}).",
            "Every run is 100 s of thesis-valve on the compiled backend, ideal actuators.",
            "`_ideal` is the thesis's grip and wall; the others hold the valve with spec §12's grasp",
            "(`--grasp realistic`: the valve a body of its own, a grip of 200 N m/rad and 2000 N/m that slips",
            "at 10 N m and opens 3 cm off the handle). FC's gains on the grip come from spec §6's rule on the",
            "grip's stiffness (`rate_form_gains`): the wall's, on the grip, leave a pair of eigenvalues at",
            "+26 +- 62j 1/s at rest. `_stuck` locks the valve at 30 s; `_fault` opens the grip at 40 s, and",
            "it may close again from 41 s once the end-effector has stayed within 5 mm and 0.02 rad of the",
            "handle, slower than 2 cm/s, for 0.2 s. `_gust` meets a current of 0.6 m/s along inertial -x",
            "from 40 s to 46 s, which the controller's model does not know. `_noise` adds the sensor's",
            "white noise of 0.5 N, N m (spec §6).",
            "",
            "On the realistic grasp IC and FC run with spec §12's supervisor",
            "(`usm_dyn.controllers.interaction.supervisor`; `--without-supervisor` runs without it, as `_bare`",
            "does). It expects, from the end-effector's motion, the wrench a holding grip would transmit to",
            "the viscous valve, through the sensor's own filter; it declares the grip lost when the measured",
            "wrench has fallen abruptly to the noise level while the expected one is twice the threshold, and",
            "slipping when the measured moment reaches the grip's limit less the threshold. The threshold is",
            "ten times the filtered noise's standard deviation (0.5 N, N m without noise; 1.5 with 0.5).",
            "While it holds, the task's clock, the laws' integrators and AIDC's update stop and the end-effector",
            "re-approaches the handle at the valve's estimated angle; it resumes, bumpless, once the",
            "end-effector has stayed at the hold pose for 0.4 s, and a force law's command rises again from",
            "the measured wrench over 1 s. After three slips it abandons the task and holds.",
            "The supervisor column lists its switches (`lost`, `resuming`, `task`, `slipping`, `abandoned`).",
            "",
            *table(rows),
            "",
            "## What the runs show",
            "",
            *findings(rows),
            "",
            "## Figures",
            "",
            "Per run: the grip's state and the supervisor's mode; the valve's angle against the end-effector's",
            "roll; the moment about the valve axis, true, measured, expected by the supervisor and (FC)",
            "commanded; the largest thrust.",
            "",
            figures,
            "",
            "## What is missing",
            "",
            "- The supervisor runs with continuous control only: a sampled controller (spec §11) would test its",
            "  rules at its samples, and the generated controller step does not carry it yet.",
            "- A run with sensor noise takes minutes, with or without the supervisor and on the ideal grasp too:",
            "  BDF resolves the noise through the sensor's filter and the loops at rtol 1e-6, in steps of about",
            "  0.4 ms. The noise's own content sets the steps, not the kinks of its interpolation (10 s of FC on the",
            "  grasp: 63 854 evaluations with samples every 10 ms, 18 743 every 50 ms; 10 s of IC with the samples",
            "  blended to C2 or C3 instead of linearly took as long), and a looser tolerance is not enough (10 s of",
            "  IC: 11.5 s of wall at rtol 1e-6, 3.3 s at 1e-3). Each evaluation costs about 0.2 ms in scipy's BDF",
            "  and the loop's Python observers, so under 10 s a run needs the integration in C with the noise and",
            "  the grasp's events inside it (CVODES holds inputs constant between breakpoints and locates no events).",
            "- FC's force law in a channel where nothing pushes back integrates the sensor's noise into the pose",
            "  (spec §6's rate form acts in all six). On the realistic grasp FC acts where the grip pushes back",
            "  (its three forces and the moment about the valve axis: `--fc-channels contact`, the default there);",
            "  on the thesis's ideal grasp the wall is one-sided, so that channel is free whenever the end-effector",
            "  backs off it (`fc_ideal_noise` above): a noisy sensor there needs a force law that knows when the wall",
            "  is touched, which spec §6 does not give.",
            "- The slip rule flags a moment within its threshold of the grip's limit: under noise a moment that",
            "  comes near the limit without slipping is reported as a slip (`fc_fault_noise`, after the re-grasp).",
            "",
        ]
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m usm_dyn.experiments.studies.contact_loss")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--only", nargs="*", default=None, choices=list(CASES), help="runs to make (default: all)")
    args = parser.parse_args(argv)
    sidecar = args.out.with_suffix(".json")
    data = json.loads(sidecar.read_text()) if sidecar.exists() else {"rows": {}}
    names = args.only or list(CASES)
    data["rows"].update(measure(names, args.out.with_suffix(""), log=lambda m: print(m, file=sys.stderr)))
    data["date"] = datetime.date.today().isoformat()
    data["machine"] = f"{platform.machine()}, Python {platform.python_version()}"
    write_text_atomic(sidecar, json.dumps(data, indent=1) + "\n")
    write_text_atomic(args.out, report(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The Markdown of ``capaman reproduce``'s report (``report.md``), from the run's data (what
``reproduce.json`` holds) and the verdict of each validated optimum: the summary screen, the
paper's table beside ours, the cross-validation, each case's figures, the fronts, the timings and
the settings."""

from __future__ import annotations

import json
from pathlib import Path

from capaman_sim.recording.rendering import speed_label
from validate.presentation import failed_metrics
from validate.report import metric_table

from .calibration_markdown import calibration_words, paper_calibration_markdown


def machine_line(data: dict) -> str:
    """One sentence on the machine the times were measured on."""
    m = data["machine"]
    load = m.get("load_average_1_5_15_min")
    end = m.get("load_average_at_end")
    text = f"{m['logical_cpus']} logical CPUs ({m['usable_cpus']} usable by the run), {m['cpu_model']}, {m['platform']}"
    if load:
        text += f"; load average (1, 5, 15 min) {load[0]:g} / {load[1]:g} / {load[2]:g} at the start"
        if end:
            text += f", {end[0]:g} / {end[1]:g} / {end[2]:g} at the end"
        text += " (a load above the CPU count means other work shared the machine)"
    return text + "."


def _figure(path: str, caption: str) -> list[str]:
    return [f"![{caption}]({path})", ""]


def rest_accel_lines(data: dict) -> list[str]:
    """The rest-accel optima beside the paper-faithful ones: f, T, peak torque, and the
    feedback-alone torque figure over the whole motion (no start window) and its start window."""
    lines = [
        "| case | paper-faithful: f | T (s) | peak torque (N m) | feedback alone, whole motion | start window (ms) "
        "| rest accel: f | T (s) | peak torque (N m) | feedback alone, whole motion | start window (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in data["cases"].values():
        cells = []
        for side in (c, c["rest_accel"]):
            figures = side["validation"]["figures"]
            cells.append(
                f"{side['objective'][side['best_method']]:.4f} ({side['best_method']}) | "
                f"{side['T']:.3f} | {side['peak_torque']:.2f} | {figures['feedback_rms_rel_whole_motion']:.1e} | "
                f"{1e3 * figures['start_window']:.1f}"
            )
        lines.append(f"| {c['name']} | " + " | ".join(cells) + " |")
    return lines


def limits_cost_lines(cases: dict) -> list[str]:
    """What the robot's limits cost in f: each case's validated optimum (under the limits) beside
    SLSQP's optimum of the paper's problem without them (``--limits none``), with the peak crank
    acceleration and torque of each."""
    keys = [k for k in cases if cases[k].get("without_limits")]
    if not keys:
        return []
    lines = [
        "What the robot's limits cost: each case's validated optimum (under the motor, joint and servo",
        "limits of `optimize.limits`) beside SLSQP's optimum of the paper's problem without them",
        "(`capaman optimize --limits none`), which the reference servo need not be able to follow:",
        "",
        "| case | f with limits | peak accel (rad/s^2) | peak torque (N m) | f without | peak accel (rad/s^2) | "
        "peak torque (N m) | cost in f |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        c, free = cases[k], cases[k]["without_limits"]
        f = c["objective"][c["best_method"]]
        lines.append(
            f"| {c['name']} | {f:.4f} ({c['best_method']}, N_p = {c['n_points']}) | "
            f"{c['peak_acceleration']:.0f} | {c['peak_torque']:.3f} | {free['objective']:.4f} | "
            f"{free['peak_acceleration']:.0f} | {free['peak_torque']:.3f} | {f - free['objective']:+.4f} |"
        )
    return lines


VIEWER_SHOT = "viewer/{stem}_3_played.png"  # scripts/viewer_check.py LOG --out OUT/viewer, after Play


def summary_lines(data: dict, verdicts: dict, out: Path | None = None) -> list[str]:
    """The screen a reviewer reads first: per case the best optimum, its f against the paper's
    (section 6; none for a case the paper does not optimise) and the verdict of its replay in
    MuJoCo, with its log, video and result; then the viewer screenshot of the first case, shown
    when ``out`` holds one (the job opens no browser: see :data:`VIEWER_SHOT`)."""
    paper = data.get("paper_calibration", {}).get("cases", {})
    lines = [
        "## Summary",
        "",
        "| case | best optimum | f | paper's f | replay in MuJoCo | files |",
        "|---|---|---|---|---|---|",
    ]
    for key, c in data["cases"].items():
        f, paper_f = c["objective"][c["best_method"]], paper.get(key, {}).get("paper", {}).get("f")
        verdict = verdicts[key]
        judged = (
            "all figures within tolerance"
            if verdict.all_passed
            else "**fails** " + ", ".join(f"`{name}`" for name in failed_metrics(verdict))
        )
        lines.append(
            f"| {c['name']} | {c['best_method']}, T = {c['T']:.4f} s | {f:.5f} | "
            + (f"{paper_f:.5f}" if paper_f is not None else "none")
            + f" | {judged} | "
            f"[log]({c['log']}), [video]({c['video']}), [result]({c['results'][c['best_method']]}) |"
        )
    lines += [
        "",
        "f = K1 E/E0 + K2 T/T0 (eq. 13) of the case's validated optimum; the tables below give every",
        "method, the calibrated model and every figure of each replay.",
    ]
    if data["cases"]:
        first = next(iter(data["cases"].values()))
        shot = VIEWER_SHOT.format(stem=Path(first["log"]).stem)
        shown = (
            out is not None
            and (out / shot).is_file()  # and of this run's log, not an older one
            and (out / shot).stat().st_mtime >= (out / first["log"]).stat().st_mtime
        )
        lines += [
            "",
            f"Seen in Foxglove Studio 1.48 (headless chromium, the shipped layout, after Play): "
            f"`python3 scripts/viewer_check.py {first['log']} --out viewer` in this folder writes "
            + (f"[{shot}]({shot})" if shown else f"`{shot}`")
            + " and checks it; the job itself opens no browser (a minute a log, past its time budget).",
        ]
        if shown:
            lines += ["", f"![{first['name']} in Foxglove]({shot})"]
    return lines + [""]


def report_markdown(data: dict, verdicts: dict, out: Path | None = None) -> str:
    """The report of a reproduction: its data and the verdict of each case's validated optimum
    (``{key: Verdict}``); ``out``, its folder, where a viewer screenshot may be shown."""
    lines = [
        "# CaPaMan: optimal trajectories reproduced and cross-validated in MuJoCo",
        "",
        "Saramago, Rosa and Oliveira, *Optimal trajectory of a parallel structure for different combinations",
        f"of the input angles*, section 6, rerun on the model `{data['settings']['model']}`"
        + calibration_words(data["settings"]["calibration"])
        + (" (**quick run: small budgets**)." if data["quick"] else "."),
        "",
    ]
    lines += summary_lines(data, verdicts, out)
    lines += _optimisation_lines(data)
    lines += paper_calibration_markdown(data, verdicts)
    lines += _cross_validation_lines(data, verdicts)
    lines += _case_figure_lines(data)
    lines += _front_lines(data)
    lines += _timing_lines(data)
    lines += [
        "## Settings and versions",
        "",
        "```",
        json.dumps({"settings": data["settings"], "versions": data["versions"], "machine": data["machine"]}, indent=1),
        "```",
        "",
    ]
    return "\n".join(lines)


def _optimisation_lines(data: dict) -> list[str]:
    """The paper's table beside ours (``data["comparison"]``), and whether every optimum keeps
    its angle bounds on the finer grid."""
    lines = [
        "## Optimisation: the paper's table beside ours",
        "",
        "The objective is eq. 13, f = K1 E/E0 + K2 T/T0, with E the absolute actuator work. Our joules are",
        "not the paper's: its dimensions, masses and units are unknown (`docs/cases.md`), so compare the",
        "optimal times, the relative energy change and f; the next section explains the gap and reproduces",
        "the paper's table on a model calibrated to its own numbers.",
        "",
        "```",
    ]
    lines += data["comparison"] + ["```", "", f"Wall times (s) measured on {machine_line(data)}", ""]
    failed = [k for k, ok in data["bounds_on_finer_grid"].items() if not ok]
    return lines + [
        (
            "Every optimum, here and on the calibrated model below, keeps alpha_k within [alpha_k^l, alpha_k^u] "
            "on a grid ten times finer than the optimiser's."
            if not failed
            else f"**Angle bounds broken on the finer grid by: {', '.join(failed)}.**"
        ),
        "",
    ]


def _cross_validation_lines(data: dict, verdicts: dict) -> list[str]:
    """Every figure of each case's validated optimum, what the limits cost, and the rest-accel
    optima beside the paper-faithful ones; then the verdict of the whole."""
    numbers = list(data["cases"])
    lines = [
        "## Cross-validation of each optimum in MuJoCo",
        "",
        "Each case's best optimum (the lowest f on the check grid of every method and basis above, each",
        "optimised under the robot's motor, joint and servo limits) is replayed in the closed-chain MJCF",
        "model, and these verdicts decide the exit status. The replay: inverse replay, a",
        "feedback-alone servo with no analytic input, feed-forward plus a soft servo, and open loop",
        "(`validate/verdict.py` gives each tolerance and its reason). Every figure is taken at the",
        "model's own timestep with its own integrator (RK4, the plan looked up at every stage); the",
        "feedback-alone torque and tracking figures leave out the start window in which the servo answers",
        "the step in planned acceleration at t = 0, derived from the servo's bandwidth, and the whole",
        "motion is reported beside them.",
        "",
    ]
    lines += metric_table({key: verdicts[key] for key in numbers}, {key: data["cases"][key]["name"] for key in numbers})
    lines += [""] + limits_cost_lines(data["cases"])
    lines += [
        "",
        "### Zero end accelerations (`--rest accel`)",
        "",
        "The paper's splines start and stop at rest with zero rates but not zero accelerations, so an",
        "optimum starts with a step in acceleration that no servo follows at once (the start window",
        "above). The same optimisers with zero end accelerations as well (the first and last three",
        "control points at the end angles, six free control points per leg, `capaman optimize --rest accel`)",
        "give optima a servo follows from rest: their feedback-alone figure holds over the whole motion,",
        "with no start window. E0 and T0 are the paper's in both.",
        "",
    ]
    lines += rest_accel_lines(data)
    rest_keys = [key for key in verdicts if key.endswith("_restaccel")]
    lines += ["", "Every figure of the rest-accel optima:", ""]
    lines += metric_table(
        {key: verdicts[key] for key in rest_keys},
        {key: data["cases"][key.removesuffix("_restaccel")]["name"] + " rest accel" for key in rest_keys},
    )
    return lines + [
        "",
        (
            "**All validation figures of the validated optima within tolerance.**"
            if data["all_passed"]
            else "**Some validation figures of the validated optima exceed their tolerance.**"
        ),
        "",
    ]


def _case_figure_lines(data: dict) -> list[str]:
    """Each case's log, video and results, and its angle, path and torque figures inline."""
    lines = [
        "## Each case: angles, path, torques",
        "",
        "Crank angles against time (the paper's Fig. 3, 5, 6, 8, 9), the platform centre's path with equal",
        "scales on the three axes (Fig. 4, 7), and the analytic torque against MuJoCo's for the best optimum.",
        "A curve that another one covers is named in the legend. Each log opens in Foxglove with the",
        "repository's layout `foxglove/capaman.layout.json`; each video plays the motion slowed down, with",
        "the first and last pose held half a second.",
        "",
    ]
    for c in data["cases"].values():
        lines += [
            f"### {c['name']}: {c['best_method']} optimum, T = {c['T']:.4f} s, E = {c['energy']['absolute']:.4f} J",
            "",
            f"Log [{c['log']}]({c['log']}) ({c['log_bytes'] / 1024:.0f} KiB); video [{c['video']}]({c['video']}) "
            f"({c['video_frames']} frames, {c['video_seconds']:.1f} s on screen at {speed_label(c['video_speed'])}); "
            "results "
            + ", ".join(
                [f"[{m}]({p})" for m, p in c["results"].items()]
                + [f"[{m}, rest accel]({p})" for m, p in c["rest_accel"]["results"].items()]
            )
            + ".",
            "",
        ]
        lines += _figure(c["figures"]["angles"], f"{c['name']}: crank angles")
        lines += _figure(c["figures"]["path"], f"{c['name']}: path of the platform centre")
        lines += _figure(c["figures"]["torque"], f"{c['name']}: analytic against simulated torque")
    return lines


def _front_lines(data: dict) -> list[str]:
    """The hypervolume of each energy-time front, and the fronts inline."""
    lines = [
        "## Energy-time fronts",
        "",
        "Minimum energy at fixed duration (epsilon-constraint) and NSGA-II; hypervolume on (E/E0, T/T0)",
        "up to the reference point (2, 4).",
        "",
        "| case | epsilon-constraint | NSGA-II | initial shape, time-scaled | figure |",
        "|---|---|---|---|---|",
    ]
    for front in data["fronts"].values():
        hv = front["hypervolume"]
        lines.append(
            f"| {front['name']} | {hv['epsilon_constraint']:.4f} | {hv['nsga2']:.4f} | {hv['time_scaling']:.4f} | "
            f"[{front['figure']}]({front['figure']}) |"
        )
    lines.append("")
    for front in data["fronts"].values():
        lines += _figure(front["figure"], f"{front['name']}: energy-time front")
    return lines


def _timing_lines(data: dict) -> list[str]:
    """Each case's stages, the fronts, the calibrated table and the whole run, in wall seconds,
    beside the machine they were measured on."""
    lines = [
        "## Timings",
        "",
        f"Measured on {machine_line(data)}",
        "",
        "| case | timescale (s) | GA (s) | SLSQP (s) | CMA-ES (s) "
        "| replay, validation, log (s) | video (s) | figures (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in data["cases"].values():
        w = c["wall_time"]
        lines.append(
            f"| {c['name']} | "
            + " | ".join(
                f"{w[k]:.2f}"
                for k in ("timescale", "ga", "slsqp", "cmaes", "replay_and_validation", "video", "figures")
            )
            + " |"
        )
    return lines + [
        "",
        "Rest accel (SLSQP + CMA-ES) and SLSQP without the robot's limits: "
        + ", ".join(
            f"{c['name']} {' + '.join(f'{s:.1f}' for s in c['rest_accel']['wall_time'].values())} s and "
            f"{c['without_limits']['wall_time']:.1f} s"
            for c in data["cases"].values()
        )
        + ".",
        "Fronts: "
        + ", ".join(f"{f['name']} {f['wall_time']:.1f} s ({f['durations']} durations)" for f in data["fronts"].values())
        + ".",
        "Calibrated table, the four methods (and the GA's other seeds): "
        + ", ".join(
            f"{c['name']} {sum(m['wall_time'] for m in c['methods'].values()):.1f} s"
            + (f" (+{sum(c['ga_seeds']['wall_time'][1:]):.1f} s)" if len(c["ga_seeds"]["f"]) > 1 else "")
            for c in data["paper_calibration"]["cases"].values()
        )
        + ".",
        f"Whole run: {data['wall_time']:.0f} s.",
        "",
    ]

"""``capaman validate``: replay trajectories in MuJoCo, hold every metric to its tolerance, write a
report.

Writes into the output folder:

* ``report.md``: the metrics per trajectory against their tolerances, and the convergence study;
* ``validation.json``: every metric (under ``figures``), every tolerance, the convergence table
  and the settings;
* ``<key>_torque.png``: analytic against simulated crank torque per leg, and their difference
  (``key`` is the case's stable name, ``case3``, or the trajectory file's stem);
* ``convergence.png``: the replay errors against the timestep (``validate.convergence``).
"""

from __future__ import annotations

from capaman_sim.errors import CapamanError
from capaman_sim.fileio import atomic_write, check_writable_dir, write_json
from capaman_sim.simulation.replay import replay_trajectory

from .convergence import convergence_study, largest_passing_timestep, observed_orders
from .plots import plot_convergence, plot_torques
from .presentation import shown_metrics, shown_value
from .verdict import TOLERANCES, Verdict, check_outlasts_window, judge


def run_validation(
    model, params, entries, out_dir, convergence=True, progress=None, model_path=None, calibration=None
) -> dict:
    """Replay ``entries`` -- cases (their initial trajectories) or ``(key, title, trajectory)``
    triples, e.g. optimisation results -- write the report into ``out_dir`` and return the whole
    document (``all_passed`` inside: every verdict at the replay's timestep; the convergence
    study is reported apart and never enters it). Each entry needs its own key (its entry in the
    document and its plot's name): a key given twice is refused, naming it, before anything
    runs, and so is a motion that ends before its start window (:func:`~.verdict.after_window`).
    ``progress(done, total, text)``, if given, is called as each step (a replay, a convergence
    study) starts. ``calibration``, the :class:`~capaman_sim.calibration.Calibration` that made
    ``model``, is recorded."""
    entries = [
        entry if isinstance(entry, tuple) else (entry.key, entry.name, entry.initial_trajectory()) for entry in entries
    ]
    keys = [key for key, _, _ in entries]
    repeated = sorted({key for key in keys if keys.count(key) > 1})
    if repeated:  # one would replace the other in the document, the report and the plot files
        raise CapamanError(
            f"two trajectories to validate share the name '{repeated[0]}' (a case and a file, or two "
            "files of one stem in different folders): each needs its own name in the report; "
            "rename or copy one of them"
        )
    for _, _, trajectory in entries:  # a motion shorter than its start window, before anything runs
        check_outlasts_window(model, params, trajectory)
    out = check_writable_dir(out_dir)
    cases: dict[str, dict] = {}
    studies: dict[str, dict] = {}
    verdicts, titles = {}, {}
    steps = len(entries) * (2 if convergence else 1)
    report = progress or (lambda done, total, text: None)
    for number, (key, title, trajectory) in enumerate(entries):
        report(number * steps // len(entries), steps, f"{title}: replay")
        replays = replay_trajectory(model, params, trajectory)
        verdict = judge(replays, model_path)
        plot_path = out / f"{key}_torque.png"
        plot_torques(plot_path, title, replays, verdict.metrics["start_window"])
        cases[key] = {
            **verdict.to_json(),
            "figure": plot_path.name,
            "title": title,
            "T": float(trajectory.duration),
            "settings": {"feedback": replays.feedback.settings, "feedforward": replays.feedforward.settings},
        }
        if convergence:
            report(number * steps // len(entries) + 1, steps, f"{title}: convergence study")
            studies[key] = _convergence_document(model, params, trajectory)
            if len(studies) == 1:
                plot_convergence(out / "convergence.png", studies[key]["rows"])
        verdicts[key], titles[key] = verdict, title
    document = {
        "cases": cases,
        "tolerances": dict(TOLERANCES),
        "convergence": studies,
        "calibration": calibration.to_json() if calibration is not None else None,
        "all_passed": all(v.all_passed for v in verdicts.values()),
    }
    write_json(out / "validation.json", document)
    atomic_write(out / "report.md", markdown_report(document, verdicts, titles))
    report(steps, steps, "written")
    return document


def _convergence_document(model, params, trajectory) -> dict:
    """The convergence study of one trajectory as ``validation.json`` holds it: its rows, the
    observed order of the feed-forward error per time constant and, per metric, the largest
    timestep at which it passes at the model's loop time constant."""
    rows = convergence_study(model, params, trajectory)
    base = float(model.eq_solref[0, 0])
    return {
        "rows": rows,
        "observed_order_feedforward": {str(k): v for k, v in observed_orders(rows).items()},
        "largest_passing_timestep": {
            metric: largest_passing_timestep(rows, metric, base)
            for metric in ("feedforward_rms_rel", "feedback_rms_rel", "feedback_power_balance_rel")
        },
    }


def validation_summary(document: dict) -> list[str]:
    """A few lines on a validation document: per trajectory, whether every held metric is within
    its tolerance, or which are not (value > tolerance)."""
    lines = []
    for key, entry in document["cases"].items():
        held = entry["passed"]
        failed = [k for k, ok in held.items() if not ok]
        if not failed:
            text = f"all {len(held)} held figures within tolerance"
        else:
            text = "OVER TOLERANCE: " + ", ".join(
                f"{k} {entry['figures'][k]:.2e} > {entry['tolerances'][k]:.0e}" for k in failed
            )
        lines.append(f"{entry.get('title', key)}: {text}")
    lines.append("all figures within tolerance" if document["all_passed"] else "SOME FIGURES EXCEED THEIR TOLERANCE")
    return lines


def cell_text(text: str) -> str:
    """``text`` for a Markdown table cell: a bare | would split the row (``|lambda| h``)."""
    return text.replace("|", "\\|")


def _cell(verdict: Verdict, key: str) -> str:
    if key not in verdict.metrics:
        return ""
    passed = verdict.passed
    text = shown_value(verdict.metrics[key], verdict.tolerances.get(key), passed.get(key))
    if key in passed:
        text += " ✓" if passed[key] else " **✗**"
    return text


def metric_table(verdicts: dict, titles: dict) -> list[str]:
    """The Markdown table of every metric (rows) per replayed trajectory (columns), from
    ``{key: Verdict}``, each at the replay's timestep, and the start window left out."""
    keys = list(verdicts)
    lines = ["| figure | tolerance | " + " | ".join(titles[k] for k in keys) + " |", "|" + "---|" * (2 + len(keys))]
    for key, run, label in shown_metrics(verdicts.values()):
        tolerances = next((verdicts[k].tolerances for k in keys if key in verdicts[k].tolerances), TOLERANCES)
        limit = f"{tolerances[key]:.0e}" if key in tolerances else ""
        name = f"{run}: {label}" if run else label
        lines.append(f"| {cell_text(name)} | {limit} | " + " | ".join(_cell(verdicts[k], key) for k in keys) + " |")
    lines.append(
        "| feedback alone: start window left out (ms) | | "
        + " | ".join(f"{1e3 * verdicts[k].metrics['start_window']:.1f}" for k in keys)
        + " |"
    )
    lines.append(
        "| timestep (ms), servo max abs(lambda) h | | "
        + " | ".join(
            f"{1e3 * verdicts[k].metrics['timestep']:g}, {verdicts[k].metrics['servo_lambda_h']:.2f}" for k in keys
        )
        + " |"
    )
    return lines


def markdown_report(document: dict, verdicts: dict, titles: dict) -> str:
    """The Markdown summary of a validation document and its verdicts (``{key: Verdict}``)."""
    lines = [
        "# capaman-sim: analytic torques against MuJoCo",
        "",
        "Each case's trajectory is replayed in the closed-chain MJCF model: inverse replay (MuJoCo's",
        "inverse dynamics at the assembled states), feedback alone (a PD servo on the plan, no analytic",
        "input), feed-forward plus a soft PD, and open loop. Tolerances and their reasons are in",
        "`validate/verdict.py`.",
        "",
    ]
    calibration = document.get("calibration")
    if calibration:
        lines += [
            f"Model calibration: **{calibration['name']}**, gravity {calibration['gravity']:.6g} m/s^2"
            + (
                " (fitted to the paper's own E0 pairs, `capaman calibrate`)."
                if calibration["name"] != "nominal"
                else " (the model file's own)."
            ),
            "",
        ]
    numbers = list(document["cases"])
    lines += metric_table(verdicts, titles)
    energy = " | ".join(
        f"{document['cases'][n]['figures']['energy_analytic']['absolute']:.4g} / "
        f"{document['cases'][n]['figures']['energy_feedback']['absolute']:.4g}"
        for n in numbers
    )
    lines.append(f"| absolute energy, analytic / simulated (J) | | {energy} |")
    lines += [
        "",
        "Figures: "
        + ", ".join(f"[{document['cases'][n].get('title', n)}]({document['cases'][n]['figure']})" for n in numbers),
        "",
    ]
    if document["convergence"]:
        lines += convergence_lines(document["convergence"])
    lines.append(
        "**All figures within tolerance.**" if document["all_passed"] else "**Some figures exceed their tolerance.**"
    )
    return "\n".join(lines) + "\n"


def convergence_lines(studies: dict) -> list[str]:
    """The Markdown section of the convergence studies ``{key: study}`` of a validation document
    (:func:`_convergence_document`), with the convergence plot."""
    lines = [
        "## Convergence study (never part of the verdict)",
        "",
        "Each trajectory again at other timesteps and at twice the loop time constant, with the",
        "verdict's figures (✓ where a figure is within its tolerance). Feed-forward runs isolate the",
        "numerical error; the feedback-alone figure adds the servo's own lag. MuJoCo clamps a loop time",
        "constant below twice the timestep to twice the timestep (column 'effective'); a timestep too",
        "large for a servo is refused (`capaman_sim/simulation/servo.py`).",
        "",
        "| case | loop time constant (ms) | effective (ms) | timestep (ms) | mode "
        "| RMS d tau / RMS tau | power balance | loop violation (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n, study in studies.items():
        for r in study["rows"]:
            lines.append(
                f"| {n} | {1e3 * r['loop_timeconst']:g} | {1e3 * r['effective_timeconst']:g} | "
                f"{1e3 * r['timestep']:g} | {r['mode']} | {_convergence_result(r)}"
            )
        orders = "; ".join(
            f"{1e3 * float(tc):g} ms: " + ", ".join(f"{o:.2f}" for o in v)
            for tc, v in study["observed_order_feedforward"].items()
        )
        passing = ", ".join(
            f"{k} {'-' if v is None else f'{1e3 * v:g} ms'}" for k, v in study["largest_passing_timestep"].items()
        )
        lines.append(
            f"| {n} | observed order of the feed-forward error per halving: {orders}; largest timestep "
            f"within tolerance: {passing} | | | | | | |"
        )
    return lines + ["", "![convergence](convergence.png)", ""]


def _convergence_result(row: dict) -> str:
    """The last three cells of a convergence row: the torque metric and power balance (✓ or ✗
    where held) and the loop violation, or why the run has none (diverged, refused)."""
    if "diverged" in row or "refused" in row:
        why = "diverged" if "diverged" in row else "refused"
        return f"{why}: {cell_text(row[why])} | | |"

    def mark(key: str) -> str:
        return (" ✓" if row["passes"][key] else " ✗") if key in row["passes"] else ""

    metric = "feedforward_rms_rel" if row["mode"] == "feedforward" else "feedback_rms_rel"
    balance = (
        f"{row['feedback_power_balance_rel']:.2e}{mark('feedback_power_balance_rel')}"
        if "feedback_power_balance_rel" in row
        else ""
    )
    return f"{row['rms_rel']:.2e}{mark(metric)} | {balance} | {row['loop_violation']:.2e} |"

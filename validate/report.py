"""``capaman validate``: replay cases in MuJoCo, hold every figure to its tolerance, write a report.

Writes into the output folder:

* ``report.md``: the figures per case against their tolerances, and the convergence study;
* ``validation.json``: every figure, every tolerance, the convergence table and the settings;
* ``case<N>_torque.png``: analytic against simulated crank torque per leg, and their difference;
* ``convergence.png``: the replay errors against the timestep.

The convergence study replays each case at timesteps of 2, 1, 0.5 and 0.25 ms and at two loop
time constants (the model's and twice it). It measures the feed-forward run, whose remaining
torque difference is numerical: it should shrink in proportion to the timestep (Euler is first
order), and so should the loop violation. The feedback-alone servo is explicit and stable up to
about 0.75 ms; at 1 and 2 ms its divergence is reported as such, not hidden.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from capaman_sim.comparison import FIGURE_LABELS, TOLERANCES, refine_numerical, replay_case, rms, summarise
from capaman_sim.dynamics import rnea
from capaman_sim.errors import CapamanError
from capaman_sim.replay import DEFAULT_TRANSIENT, SimulationDiverged, dynamic_replay

from .figures import pyplot

TIMESTEPS = (0.002, 0.001, 0.0005, 0.00025)


def convergence_study(model, params, trajectory, timesteps=TIMESTEPS, timeconsts=None):
    """Rows of replay errors per (loop time constant, timestep, mode)."""
    base = float(model.eq_solref[0, 0])
    timeconsts = timeconsts or (base, 2 * base)
    rows = []
    for tc in timeconsts:
        for dt in timesteps:
            for mode in ("feedforward", "feedback"):
                row = {"loop_timeconst": tc, "effective_timeconst": max(tc, 2 * dt), "timestep": dt, "mode": mode}
                try:
                    run = dynamic_replay(model, params, trajectory, mode=mode, timestep=dt, loop_timeconst=tc)
                except SimulationDiverged as exc:
                    row.update(diverged=str(exc))
                    rows.append(row)
                    continue
                plan = [trajectory(run.t, d) for d in range(3)]
                tau = rnea(params, *plan).tau
                after = run.t >= DEFAULT_TRANSIENT
                row.update(rms_rel=rms(run.tau[after] - tau[after]) / rms(tau[after]),
                           loop_violation=float(np.max(run.loop_violation)),
                           tracking=float(np.max(np.abs(run.alpha - plan[0]))))
                rows.append(row)
    return rows


def observed_orders(rows, mode="feedforward", key="rms_rel"):
    """log2 of the error ratio between successive halvings of the timestep, per time constant."""
    orders = {}
    for tc in sorted({r["loop_timeconst"] for r in rows}):
        series = sorted((r["timestep"], r[key]) for r in rows
                        if r["loop_timeconst"] == tc and r["mode"] == mode and key in r)
        orders[tc] = [float(np.log2(b[1] / a[1])) for a, b in zip(series, series[1:])]
    return orders


def plot_torques(path, name, comparison):
    """Analytic, inverse-replay and simulated torque per leg, and their differences (PNG)."""
    plt = pyplot()

    t = comparison.t
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for k in range(3):
        ax = axes[0, k]
        ax.plot(t, comparison.tau_analytic[:, k], "k-", lw=2, label="analytic (Newton-Euler)")
        ax.plot(t, comparison.inverse.tau[:, k], "c:", lw=2, label="MuJoCo inverse replay")
        ax.plot(t, comparison.feedback.tau[:, k], "r--", lw=1, label="MuJoCo feedback alone")
        ax.set_title(f"{name}, leg {k + 1}")
        ax.set_ylabel("tau (N m)")
        diff = axes[1, k]
        diff.plot(t, comparison.feedback.tau[:, k] - comparison.tau_analytic[:, k], "r-", lw=1, label="feedback - analytic")
        diff.plot(t, comparison.feedforward.tau[:, k] - comparison.tau_analytic[:, k], "b-", lw=1,
                  label="feed-forward - analytic")
        diff.axvspan(0, comparison.transient, color="0.9", label="start-up transient")
        lim = 5 * np.std(comparison.feedback.tau[t >= comparison.transient, k]
                         - comparison.tau_analytic[t >= comparison.transient, k]) + 1e-6
        diff.set_ylim(-lim, lim)
        diff.set_xlabel("t (s)")
        diff.set_ylabel("d tau (N m)")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_convergence(path, rows):
    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for tc in sorted({r["loop_timeconst"] for r in rows}):
        for mode, style in (("feedforward", "o-"), ("feedback", "s--")):
            pts = sorted((r["timestep"], r.get("rms_rel"), r.get("loop_violation")) for r in rows
                         if r["loop_timeconst"] == tc and r["mode"] == mode and "rms_rel" in r)
            if not pts:
                continue
            dt, rms, loop = (np.array(x, dtype=float) for x in zip(*pts))
            label = f"{mode}, loop time constant {1e3 * tc:g} ms"
            axes[0].loglog(1e3 * dt, rms, style, label=label)
            axes[1].loglog(1e3 * dt, loop, style, label=label)
    axes[0].set_xlabel("timestep (ms)")
    axes[0].set_ylabel("RMS torque difference / RMS torque")
    axes[1].set_xlabel("timestep (ms)")
    axes[1].set_ylabel("max loop violation (m)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


PINOCCHIO_TOLERANCE = 1e-6  # same parameters, independent recursion: only round-off may differ


def add_pinocchio_figure(summary: dict, model_path, params, trajectory, comparison) -> dict:
    """Add Pinocchio's third opinion (``validate.pinocchio_check``) to ``summary`` when the ``pin``
    package is installed: max |tau_pinocchio - tau_analytic| / max |tau_analytic| on the
    simulation grid, held to :data:`PINOCCHIO_TOLERANCE`."""
    from .pinocchio_check import available, pinocchio_torques

    if model_path is None or not available():
        return summary
    tau = pinocchio_torques(model_path, params, trajectory, comparison.t)
    value = float(np.max(np.abs(tau - comparison.tau_analytic)) / np.max(np.abs(comparison.tau_analytic)))
    summary["figures"]["pinocchio_max_rel"] = value
    summary["tolerances"]["pinocchio_max_rel"] = PINOCCHIO_TOLERANCE
    summary["passed"]["pinocchio_max_rel"] = value <= PINOCCHIO_TOLERANCE
    summary["all_passed"] = all(summary["passed"].values())
    return summary


def run_validation(model, params, entries, out_dir, convergence=True, log=print, model_path=None) -> dict:
    """Replay ``entries`` -- cases (their initial trajectories) or ``(key, title, trajectory)``
    triples, e.g. optimisation results -- write the report into ``out_dir`` and return the whole
    document (``all_passed`` inside)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CapamanError(f"cannot create {out}: {exc.strerror}") from None
    document = {"cases": {}, "tolerances": dict(TOLERANCES), "convergence": {}}
    start = time.perf_counter()
    plotted_convergence = False
    for entry in entries:
        key, title, trajectory = entry if isinstance(entry, tuple) else (
            str(entry.number), entry.name, entry.initial_trajectory())
        log(f"validate {title}: replaying ({time.perf_counter() - start:.1f} s elapsed)")
        comparison = replay_case(model, params, trajectory)
        summary = refine_numerical(model, params, trajectory, summarise(comparison))
        add_pinocchio_figure(summary, model_path, params, trajectory, comparison)
        figure_path = out / f"case{key}_torque.png"
        plot_torques(figure_path, title, comparison)
        summary.update(figure=figure_path.name, title=title, T=float(trajectory.duration),
                       settings={"feedback": comparison.feedback.settings,
                                 "feedforward": comparison.feedforward.settings})
        if convergence:
            log(f"validate {title}: convergence study")
            rows = convergence_study(model, params, trajectory)
            finest = {r["loop_timeconst"]: r["rms_rel"] for r in rows
                      if r["mode"] == "feedforward" and r["timestep"] == min(TIMESTEPS) and "rms_rel" in r}
            coarse = {r["loop_timeconst"]: r["rms_rel"] for r in rows
                      if r["mode"] == "feedforward" and r["timestep"] == 0.001 and "rms_rel" in r}
            shrinks = bool(finest) and all(finest[tc] < coarse.get(tc, np.inf) for tc in finest)
            summary["passed"]["convergence_shrinks"] = shrinks
            summary["all_passed"] = summary["all_passed"] and shrinks
            document["convergence"][key] = {"rows": rows, "observed_order_feedforward": {
                str(k): v for k, v in observed_orders(rows).items()}}
            if not plotted_convergence:
                _plot_convergence(out / "convergence.png", rows)
                plotted_convergence = True
        document["cases"][key] = summary
    document["all_passed"] = all(s["all_passed"] for s in document["cases"].values())
    (out / "validation.json").write_text(json.dumps(document, indent=1))
    (out / "report.md").write_text(markdown_report(document))
    log(f"validate: wrote {out / 'report.md'} and {out / 'validation.json'} "
        f"({time.perf_counter() - start:.1f} s)")
    return document


def _cell(summary: dict, key: str) -> str:
    if key not in summary["figures"]:
        return ""
    text = f"{summary['figures'][key]:.2e}"
    refined = [r for r in summary.get("refined", []) if key in r]
    if key in summary["passed"]:
        limit = summary["tolerances"].get(key, np.inf)
        if summary["passed"][key] and refined and summary["figures"][key] > limit:
            first = next(r for r in refined if r[key] <= limit)
            return f"{text}; {first[key]:.2e} ✓ at {1e3 * first['timestep']:g} ms"
        text += " ✓" if summary["passed"][key] else " **✗**"
    return text


def figure_table(summaries: dict, titles: dict) -> list[str]:
    """The Markdown table of every comparison figure (rows) per replayed trajectory (columns).
    A numerical figure that meets its tolerance only at a refined timestep shows both values."""
    keys = list(summaries)
    lines = ["| figure | tolerance | " + " | ".join(titles[k] for k in keys) + " |", "|" + "---|" * (2 + len(keys))]
    for key, run, label in FIGURE_LABELS:
        if not any(key in summaries[k]["figures"] for k in keys):
            continue
        tolerances = next((summaries[k]["tolerances"] for k in keys if key in summaries[k]["tolerances"]), TOLERANCES)
        limit = f"{tolerances[key]:.0e}" if key in tolerances else ""
        escaped = label.replace("|", "\\|")  # a bare | would split the Markdown table
        lines.append(f"| {run}: {escaped} | {limit} | " + " | ".join(_cell(summaries[k], key) for k in keys) + " |")
    return lines


def markdown_report(document: dict) -> str:
    """The Markdown summary of a validation document."""
    lines = ["# capaman-sim: analytic torques against MuJoCo", "",
             "Each case's trajectory is replayed in the closed-chain MJCF model: inverse replay (MuJoCo's",
             "inverse dynamics at the assembled states), feedback alone (a PD servo on the plan, no analytic",
             "input), feed-forward plus a soft PD, and open loop. Tolerances and their reasons are in",
             "`capaman_sim/comparison.py`.", ""]
    numbers = list(document["cases"])
    lines += figure_table({n: document["cases"][n] for n in numbers},
                          {n: document["cases"][n].get("title", f"case {n}") for n in numbers})
    energy = " | ".join(f"{document['cases'][n]['figures']['energy_analytic']['absolute']:.4g} / "
                        f"{document['cases'][n]['figures']['energy_feedback']['absolute']:.4g}" for n in numbers)
    lines.append(f"| absolute energy, analytic / simulated (J) | | {energy} |")
    lines += ["", "Figures: " + ", ".join(f"[{document['cases'][n].get('title', n)}]({document['cases'][n]['figure']})"
                                          for n in numbers), ""]
    if document["convergence"]:
        lines += ["## Convergence study", "",
                  "Feed-forward runs isolate the numerical error; feedback-alone runs add the servo's own lag,",
                  "which does not depend on the timestep. MuJoCo clamps a loop time constant below twice the",
                  "timestep to twice the timestep (column 'effective').", "",
                  "| case | loop time constant (ms) | effective (ms) | timestep (ms) | mode | RMS d tau / RMS tau | loop violation (m) |",
                  "|---|---|---|---|---|---|---|"]
        for n, study in document["convergence"].items():
            for r in study["rows"]:
                if "diverged" in r:
                    result = f"diverged: {r['diverged']} | |"
                else:
                    result = f"{r['rms_rel']:.2e} | {r['loop_violation']:.2e} |"
                lines.append(f"| {n} | {1e3 * r['loop_timeconst']:g} | {1e3 * r['effective_timeconst']:g} | "
                             f"{1e3 * r['timestep']:g} | {r['mode']} | {result}")
            orders = "; ".join(f"{1e3 * float(tc):g} ms: " + ", ".join(f"{o:.2f}" for o in v)
                               for tc, v in study["observed_order_feedforward"].items())
            lines.append(f"| {n} | observed order of the feed-forward error per halving | | | | {orders} | |")
        lines += ["", "![convergence](convergence.png)", ""]
    lines.append("**All figures within tolerance.**" if document["all_passed"] else "**Some figures exceed their tolerance.**")
    return "\n".join(lines) + "\n"

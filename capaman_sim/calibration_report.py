"""What the paper's own numbers say about its model and units: ``capaman calibrate``.

* the law E(T) = A / T^2 + G read off the paper's table (cases 1/4 and 2/5 are one motion each at
  T0 = 0.3 s and 1 s), the durations it implies for time scaling, and how far the paper's optima
  lie above its own time-scaled initial trajectories;
* the fit of the effective gravity (:mod:`capaman_sim.calibration`) from each motion pair and
  jointly, and E0 of all five cases after one overall unit factor, with residuals (case 3 shown,
  not fitted: the paper gives its leg ranges as intervals, not directions);
* hypotheses of units the paper's program may have used, each mapping the nominal model to what
  that program would have printed, with its A/G and E0(1)/E0(4), excluded or not and by what;
* the eight direction choices of case 3's intervals on the calibrated model, E0 against the paper.

Every figure is computed here from the model and the case files; nothing is copied in.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable

import numpy as np

from .calibration import (
    FIT_CASES,
    PAIRS,
    fit_gravity,
    initial_energy_at,
    paper_calibration_of,
    with_gravity,
)
from .cases import case_from_dict, load_case
from .dynamics import rnea
from .energy import energy
from .evaluation import trajectory_energy
from .model import RobotParameters
from .trajectory import OPTIMISER_SAMPLES

PARAMETER = "effective gravity g_eff (m/s^2), along the model's own gravity direction"
WHY = (
    "A/G is the one ratio the paper's table fixes, and masses cannot move it (a common mass factor leaves "
    "it, their layout moves it only between 0.055 and 0.076 s^2); lengths x L and gravity / L are the same "
    "robot in every ratio, and gravity is one MJCF option where a length scale would rescale every body, "
    "geom, site, range, keyframe, mass and inertia and the loop solver's absolute errors"
)
TOL_A_OVER_G = 0.10  # a hypothesis is excluded when its A/G is off the paper's by more than this ...
TOL_RATIO = 0.05  # ... or its E0(1)/E0(4) by more than this (the paper's own pairs differ by 2.7 %)
DEG = 180.0 / math.pi


def _paper(cases) -> dict:
    return {n: load_case(n) for n in (1, 2, 3, 4, 5)} if cases is None else {c.number: c for c in cases}


def two_point_law(E_short: float, E_long: float, T_short: float, T_long: float) -> tuple[float, float]:
    """A (J s^2) and G (J) of E(T) = A / T^2 + G through two points."""
    A = (E_short - E_long) / (T_short**-2 - T_long**-2)
    return A, E_long - A / T_long**2


def paper_law(cases=None) -> dict:
    """The paper's A, G and A/G per motion pair, the time-scaling optimum each case's A and G
    imply, T* = (2 K1 A T0 / (K2 E0))^(1/3), and how far the paper's E_opt lies above the
    initial shape stretched to the paper's own T_opt, A / T_opt^2 + G."""
    cases = _paper(cases)
    pairs, per_case = {}, {}
    for i, j in PAIRS:
        A, G = two_point_law(cases[i].paper["E0"], cases[j].paper["E0"], cases[i].T0, cases[j].T0)
        pairs[f"{i}/{j}"] = {"A": A, "G": G, "A_over_G": A / G}
        for n in (i, j):
            c, p = cases[n], cases[n].paper
            k1, k2 = c.weights
            T_star = (2 * k1 * A * c.T0 / (k2 * p["E0"])) ** (1 / 3)
            shape_at_T = A / p["T_opt"] ** 2 + G
            per_case[n] = {
                "T_time_scaling": T_star,
                "T_paper": p["T_opt"],
                "f_time_scaling": k1 * (A / T_star**2 + G) / p["E0"] + k2 * T_star / c.T0,
                "f_paper": k1 * p["E_opt"] / p["E0"] + k2 * p["T_opt"] / c.T0,
                "E_opt_over_time_scaled_shape": p["E_opt"] / shape_at_T - 1,
            }
    return {"pairs": pairs, "cases": {str(n): per_case[n] for n in sorted(per_case)}}


def model_a_over_g(params: RobotParameters, cases=None) -> dict:
    """A/G (s^2) of the model's initial trajectories through the same two points as the paper's."""
    cases = _paper(cases)
    out = {}
    for i, j in PAIRS:
        A, G = two_point_law(
            initial_energy_at(params, cases[i]), initial_energy_at(params, cases[j]), cases[i].T0, cases[j].T0
        )
        out[f"{i}/{j}"] = A / G
    return out


def e0_table(calibrated: RobotParameters, factor: float, cases=None) -> list[dict]:
    """E0 of every case on the calibrated model, times the unit factor, against the paper's."""
    cases = _paper(cases)
    rows = []
    for n, case in sorted(cases.items()):
        E = initial_energy_at(calibrated, case)
        rows.append(
            {
                "case": n,
                "E0_model": E,
                "E0_scaled": factor * E,
                "E0_paper": case.paper["E0"],
                "residual": factor * E / case.paper["E0"] - 1,
                "in_fit": n in FIT_CASES,
            }
        )
    return rows


def _degrees_energy(params, case, T, in_power: bool) -> float:
    """Absolute work with the rates (deg/s) and accelerations (deg/s^2) fed to the dynamics, and to
    the power too when ``in_power``: a program that mixed degrees into its dynamics."""
    grid = case.initial_trajectory(duration=T).sample(OPTIMISER_SAMPLES)
    tau = rnea(params, grid.alpha, DEG * grid.alpha_dot, DEG * grid.alpha_ddot).tau
    return float(energy(grid.t, tau, (DEG if in_power else 1.0) * grid.alpha_dot, "absolute"))


def _measure(params, case, T, measure) -> float:
    return float(trajectory_energy(params, case.initial_trajectory(duration=T), OPTIMISER_SAMPLES, measure))


def hypotheses(g: float, g_eff: float) -> list[tuple[str, Callable[..., float]]]:
    """(name, energy(params, case, T)) of each unit hypothesis: the nominal model (gravity ``g``)
    read in the paper program's supposed units. With masses fixed, lengths x L give L^2 E(g / L);
    masses x c give c E; the degree hypotheses change the rates fed to the dynamics."""
    at = lambda p, gravity: with_gravity(p, gravity)  # noqa: E731
    E = lambda p, c, T, gravity=g, measure="absolute": _measure(at(p, gravity), c, T, measure)  # noqa: E731
    inch = 1 / 0.0254
    return [
        ("nominal SI (kg, m, rad, s)", lambda p, c, T: E(p, c, T)),
        ("(a) weight entered as m (no g), masses in grams", lambda p, c, T: 1e3 * E(p, c, T, 1.0)),
        ("(a') weight entered as m (no g), masses in kg", lambda p, c, T: E(p, c, T, 1.0)),
        ("(b) lengths in mm, g in m/s^2", lambda p, c, T: 1e6 * E(p, c, T, g * 1e-3)),
        ("(b') consistent mm-kg-s", lambda p, c, T: 1e6 * E(p, c, T)),
        ("(c) lengths in cm, g in m/s^2", lambda p, c, T: 1e4 * E(p, c, T, g * 1e-2)),
        ("(c') consistent cm-kg-s", lambda p, c, T: 1e4 * E(p, c, T)),
        ("(d) masses in grams alone", lambda p, c, T: 1e3 * E(p, c, T)),
        ("(e) degrees in the rates of the power only", lambda p, c, T: DEG * E(p, c, T)),
        ("(e') degrees in the rates, dynamics and power", lambda p, c, T: _degrees_energy(p, c, T, True)),
        ("(f) degrees in the dynamics, power in rad/s", lambda p, c, T: _degrees_energy(p, c, T, False)),
        ("(g) lengths in inches, g in m/s^2", lambda p, c, T: inch**2 * E(p, c, T, g / inch)),
        ("(h) mm, weight entered as m, masses in grams", lambda p, c, T: 1e9 * E(p, c, T, 1e-3)),
        ("(i) positive work only, SI", lambda p, c, T: E(p, c, T, measure="positive")),
        ("(j) copper loss (integral of tau^2), SI", lambda p, c, T: E(p, c, T, measure="copper")),
        ("(k) signed work (eq. 12 as printed), SI", lambda p, c, T: E(p, c, T, measure="signed")),
        (f"fitted g_eff = {g_eff:.5g} m/s^2, one unit factor", lambda p, c, T: E(p, c, T, g_eff)),
    ]


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


def unit_hypotheses(nominal: RobotParameters, g_eff: float, cases=None) -> list[dict]:
    """Each hypothesis of :func:`hypotheses` with its A/G per pair, E0(1)/E0(4) and E0 residuals
    against the paper (no fitted factor, except the last, whose factor is the calibration's),
    excluded when A/G is off by more than :data:`TOL_A_OVER_G` or the ratio by more than
    :data:`TOL_RATIO`, and by which."""
    cases = _paper(cases)
    law = paper_law(cases.values())["pairs"]
    paper_ratio = cases[1].paper["E0"] / cases[4].paper["E0"]
    g = float(np.linalg.norm(nominal.gravity))
    rows = []
    tested = hypotheses(g, g_eff)
    for index, (name, energy_of) in enumerate(tested):
        fitted = index == len(tested) - 1
        with np.errstate(all="ignore"):
            E = {n: energy_of(nominal, c, None) for n, c in sorted(cases.items())}
            factor = float(np.exp(np.mean([np.log(cases[n].paper["E0"] / E[n]) for n in FIT_CASES]))) if fitted else 1.0
            a_over_g = {}
            for i, j in PAIRS:
                A, G = two_point_law(E[i], E[j], cases[i].T0, cases[j].T0)
                a_over_g[f"{i}/{j}"] = A / G if G > 0 and A > 0 else math.nan
            ratio = E[1] / E[4] if E[4] != 0 else math.nan
        reasons = [
            f"A/G {a_over_g[k]:.3g} vs {law[k]['A_over_G']:.3g} s^2 (cases {k}, "
            f"{_percent(a_over_g[k] / law[k]['A_over_G'] - 1, 0)})"
            if math.isfinite(a_over_g[k])
            else f"E(T) = A/T^2 + G has no positive A and G (cases {k})"
            for k in a_over_g
            if not abs(a_over_g[k] / law[k]["A_over_G"] - 1) <= TOL_A_OVER_G
        ]
        if not abs(ratio / paper_ratio - 1) <= TOL_RATIO:
            reasons.append(
                f"E0(1)/E0(4) {ratio:.3g} vs {paper_ratio:.3f}"
                + (f" ({_percent(ratio / paper_ratio - 1, 0)})" if math.isfinite(ratio) else "")
            )
        rows.append(
            {
                "hypothesis": name,
                "A_over_G": {k: _finite_or_none(v) for k, v in a_over_g.items()},
                "E0_1_over_E0_4": _finite_or_none(ratio),
                "unit_factor": factor,
                "E0": {str(n): _finite_or_none(factor * E[n]) for n in E},
                "E0_residual": {str(n): _finite_or_none(factor * E[n] / cases[n].paper["E0"] - 1) for n in E},
                "excluded": bool(reasons),
                "excluded_by": reasons,
            }
        )
    return rows


def case3_directions(calibrated: RobotParameters, factor: float, cases=None) -> list[dict]:
    """The eight choices of direction of case 3's intervals (each leg up, from its lower to its
    upper angle, or down) on the calibrated model: E0 x the unit factor against the paper's,
    and E(0.5 s)/E0 (the paper's T_opt is 0.50 s). The row closest to the paper is marked
    ``best`` (with its time reverse, which has the same absolute work)."""
    case3 = _paper(cases)[3]
    low = np.round(np.degrees(case3.lower), 9)
    high = np.round(np.degrees(case3.upper), 9)
    rows = []
    for down in itertools.product((False, True), repeat=3):
        start = [float(h if d else lo) for lo, h, d in zip(low, high, down, strict=True)]
        end = [float(lo if d else h) for lo, h, d in zip(low, high, down, strict=True)]
        case = case_from_dict({"start_deg": start, "end_deg": end, "weights": list(case3.weights), "T0": case3.T0})
        E = initial_energy_at(calibrated, case)
        rows.append(
            {
                "directions": ["down" if d else "up" for d in down],
                "start_deg": start,
                "end_deg": end,
                "E0_model": E,
                "E0_scaled": factor * E,
                "E0_paper": case3.paper["E0"],
                "residual": factor * E / case3.paper["E0"] - 1,
                "E_at_paper_T_over_E0": initial_energy_at(calibrated, case, case3.paper.get("T_opt", 0.5)) / E,
            }
        )
    best = min(abs(r["residual"]) for r in rows)
    files = {
        tuple(np.round(np.degrees(np.concatenate([c.start, c.end])), 9)): f"{name}.toml"
        for name, c in (("case3", case3), ("case3_fitted", load_case("case3_fitted")))
    }
    for r in rows:
        r["best"] = bool(abs(abs(r["residual"]) - best) <= 1e-9 * best)
        r["case_file"] = files.get(tuple(r["start_deg"] + r["end_deg"]))
    return rows


def calibration_report(nominal: RobotParameters, model_name: str = "") -> dict:
    """Everything ``capaman calibrate`` prints and writes, for the robot ``nominal`` (its model
    file as it is); ``model_name`` says which file."""
    start = time.perf_counter()
    cases = _paper(None)
    fit = fit_gravity(nominal, cases.values())
    record = paper_calibration_of(nominal, cases.values())
    assert record.unit_factor is not None  # the paper calibration always carries its unit factor
    calibrated = with_gravity(nominal, record.gravity)
    g_model = fit["model_gravity"]
    return {
        "model": model_name,
        "parameter": PARAMETER,
        "why": WHY,
        "calibration": record.to_json(),
        "fit": {
            "method": "E0(T0 = 0.3 s) / E0(T0 = 1 s) of the model's initial trajectories equal to the paper's; "
            "joint: least squares in the logarithm of both ratios",
            "model_gravity": g_model,
            "per_pair": {
                f"{i}/{j}": {"g_eff": g, "length_scale": g_model / g} for (i, j), g in fit["per_pair"].items()
            },
            "joint": {
                "g_eff": fit["joint"],
                "length_scale": g_model / fit["joint"],
                "ratio_residual": {f"{i}/{j}": v for (i, j), v in fit["ratio_residual"].items()},
            },
        },
        "A_over_G": {
            "paper": {k: v["A_over_G"] for k, v in paper_law(cases.values())["pairs"].items()},
            "nominal_model": model_a_over_g(nominal, cases.values()),
            "calibrated_model": model_a_over_g(calibrated, cases.values()),
        },
        "paper_law": paper_law(cases.values()),
        "unit_factor": record.unit_factor,
        "unit_factor_cases": list(FIT_CASES),
        "E0": e0_table(calibrated, record.unit_factor, cases.values()),
        "unit_hypotheses": unit_hypotheses(nominal, record.gravity, cases.values()),
        "case3_directions": case3_directions(calibrated, record.unit_factor, cases.values()),
        "case3_paper": dict(cases[3].paper),
        "wall_time": time.perf_counter() - start,
    }


def _percent(x, digits: int = 1) -> str:
    return "-" if x is None else f"{100 * x:+.{digits}f} %"


def _law_and_fit_lines(report: dict) -> list[str]:
    """The paper's E(T) = A/T^2 + G per pair of cases, and the fit of g_eff to it."""
    fit, law = report["fit"], report["paper_law"]
    lines = [
        f"model {report['model']}: calibrated by its {report['parameter']}",
        f"  why this parameter: {report['why']}.",
        "",
        "E(T) = A/T^2 + G from the paper's table (one motion at T0 = 0.3 s and 1 s per pair):",
    ]
    for pair, v in law["pairs"].items():
        lines.append(
            f"  cases {pair}: A = {v['A']:.3f} J s^2, G = {v['G']:.3f} J, A/G = {v['A_over_G']:.4f} s^2 "
            f"(nominal model {report['A_over_G']['nominal_model'][pair]:.4f}, calibrated "
            f"{report['A_over_G']['calibrated_model'][pair]:.4f})"
        )
    lines += ["", f"fit of g_eff ({fit['method']}; the model's own g = {fit['model_gravity']:g} m/s^2):"]
    for pair, v in fit["per_pair"].items():
        lines.append(f"  cases {pair} alone: g_eff = {v['g_eff']:.5f} m/s^2 (length scale L = {v['length_scale']:.4f})")
    joint = fit["joint"]
    lines.append(
        f"  joint:            g_eff = {joint['g_eff']:.5f} m/s^2 (L = {joint['length_scale']:.4f}); "
        "ratio residuals " + ", ".join(f"{k} {_percent(v, 3)}" for k, v in joint["ratio_residual"].items())
    )
    return lines


def _e0_lines(report: dict) -> list[str]:
    """E0 of every case on the calibrated model, scaled by the unit factor, against the paper's."""
    lines = [
        "",
        f"E0 on the calibrated model after one unit factor, {report['unit_factor']:.2f} paper J per model J "
        f"(least squares in log over cases {', '.join(map(str, report['unit_factor_cases']))}):",
        "  case  model (J)  x factor  paper E0  residual",
    ]
    for row in report["E0"]:
        lines.append(
            f"  {row['case']:>4}  {row['E0_model']:9.5f}  {row['E0_scaled']:8.2f}  {row['E0_paper']:8.2f}  "
            f"{_percent(row['residual'], 2):>9}"
            + ("" if row["in_fit"] else "  (not fitted: the paper gives intervals, not directions)")
        )
    lines += [
        "",
        "the paper's own numbers: time scaling of its initial shape, by its own A and G:",
        "  case  T* (s)  paper T (s)  f at T*  paper f  paper E_opt above the shape at paper T",
    ]
    for n, v in report["paper_law"]["cases"].items():
        lines.append(
            f"  {n:>4}  {v['T_time_scaling']:6.4f}  {v['T_paper']:11.3f}  {v['f_time_scaling']:7.4f}  "
            f"{v['f_paper']:7.4f}  {_percent(v['E_opt_over_time_scaled_shape'])}"
        )
    return lines


def _hypothesis_lines(report: dict) -> list[str]:
    """The unit hypotheses on the nominal model, each with what excludes it."""
    lines = [
        "",
        f"unit hypotheses on the nominal model (no fitted factor but the last; excluded if A/G is off by "
        f"more than {TOL_A_OVER_G:.0%} or E0(1)/E0(4) by more than {TOL_RATIO:.0%}):",
        f"  {'hypothesis':<50} {'A/G 1/4':>8} {'A/G 2/5':>8} {'E0(1)/E0(4)':>11}  E0 vs paper, cases 1-5",
    ]
    for h in report["unit_hypotheses"]:
        ag = [h["A_over_G"][k] for k in ("1/4", "2/5")]
        residuals = " ".join(
            f"{_percent(v):>9}" if v is None or abs(v) < 10 else f"{'x%.3g' % (1 + v):>9}"
            for v in h["E0_residual"].values()
        )
        ratio = "-" if h["E0_1_over_E0_4"] is None else f"{h['E0_1_over_E0_4']:.3f}"
        lines.append(
            f"  {h['hypothesis']:<50} "
            + " ".join(f"{'-' if x is None else f'{x:.3g}':>8}" for x in ag)
            + f" {ratio:>11}  {residuals}"
        )
        lines.append("      " + ("excluded by " + "; ".join(h["excluded_by"]) if h["excluded"] else "not excluded"))
    return lines


def _case3_lines(report: dict) -> list[str]:
    """Case 3's eight interval directions on the calibrated model."""
    lines = [
        "",
        "case 3: the eight directions of its intervals on the calibrated model (E0 x the unit factor):",
        "  legs 1 2 3       start -> end (deg)              E0     vs paper  E(paper T)/E0",
    ]
    for row in report["case3_directions"]:
        start = ", ".join(f"{x:g}" for x in row["start_deg"])
        end = ", ".join(f"{x:g}" for x in row["end_deg"])
        lines.append(
            f"  {' '.join(f'{d:<4}' for d in row['directions'])}  {start:>11} -> {end:<11}  "
            f"{row['E0_scaled']:8.2f}  {_percent(row['residual']):>9}  {row['E_at_paper_T_over_E0']:.3f}"
            + ("  best fit" if row["best"] else "")
            + (f"  {row['case_file']}" if row["case_file"] else "")
        )
    lines.append(
        "  (case3.toml reads the paper's intervals as every leg rising; case3_fitted.toml is the best fit, "
        "whose time reverse has the same absolute work)"
    )
    return lines


def format_calibration_report(report: dict) -> list[str]:
    """The lines ``capaman calibrate`` prints for ``report`` (a :func:`calibration_report`)."""
    return _law_and_fit_lines(report) + _e0_lines(report) + _hypothesis_lines(report) + _case3_lines(report)

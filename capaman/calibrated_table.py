"""The figures of the paper's table on the calibrated model (``capaman reproduce``'s calibrated
table): which cases it has, the paper's own row of each, each method's row, the GA over its seeds
and the table's conclusions."""

from __future__ import annotations

import numpy as np

from capaman_sim.cases import load_case

TIME_SCALING_CASES = ("case1", "case2", "case4", "case5")  # whose T the calibration is fitted to reproduce
T_AGREEMENT = 0.02  # s: time scaling on the calibrated model against the paper's T (issue's criterion)
STUCK_F = 0.99  # a GA run that ends above this f kept the initial trajectory, barely moved


def paper_table_cases(cases) -> list:
    """The cases of the calibrated table: those with the paper's figures, each followed, for the
    literal case 3, by case 3 with its directions fitted to the paper's E0 (``case3_fitted``)."""
    literal = load_case(3).fingerprint
    chosen = []
    for case in cases:
        if case.paper_optimum is not None:
            chosen.append(case)
            if case.fingerprint == literal:
                chosen.append(load_case("case3_fitted"))
    return chosen


def ga_statistics(runs: list, case) -> dict:
    """f over a list of GA runs (seeds 0, 1, ...): its values, mean, sd, median, extremes, the
    runs left above :data:`STUCK_F`, and how far each moved the initial trajectory's control points."""
    f = np.array([r.objective for r in runs])
    if not len(runs):
        return {"seeds": [], "f": []}
    return {
        "seeds": list(range(len(runs))),
        "f": f.tolist(),
        "T": [r.T for r in runs],
        "mean": float(f.mean()),
        "sd": float(f.std(ddof=1)) if len(runs) > 1 else None,
        "median": float(np.median(f)),
        "min": float(f.min()),
        "max": float(f.max()),
        "stuck": int(np.sum(f > STUCK_F)),
        "evaluations": [r.evaluations for r in runs],
        "shape_change_deg": [
            float(np.degrees(np.max(np.abs(r.control_points - case.initial_trajectory().control_points)))) for r in runs
        ],
        "wall_time": [r.wall_time for r in runs],
    }


def method_summary(result) -> dict:
    """T, dE = E/E0 - 1, f, evaluations and wall time of a result."""
    E = result.energy.get(result.energy_measure, float("nan"))
    return {
        "T": result.T,
        "dE": E / result.E0 - 1,
        "f": result.objective,
        "E": E,
        "E0": result.E0,
        "evaluations": result.evaluations,
        "wall_time": result.wall_time,
    }


def paper_row(case) -> dict:
    """The paper's own optimum of ``case`` (its section 6): T, dE, f (eq. 13) and E0."""
    p, (k1, k2) = case.paper_optimum, case.weights
    return {
        "T": p["T_opt"],
        "dE": p["E_opt"] / p["E0"] - 1,
        "f": k1 * p["E_opt"] / p["E0"] + k2 * p["T_opt"] / case.T0,
        "E0": p["E0"],
    }


def add_conclusions(table: dict) -> None:
    """Add to ``table`` (its ``cases`` filled in) whether time scaling meets the paper's T on
    :data:`TIME_SCALING_CASES` (``time_scaling_dT``, ``time_scaling_within``) and whether the better
    optimisers beat the paper's f on each case (``better_below_paper_f``)."""
    rows = table["cases"]
    table["time_scaling_dT"] = {
        k: rows[k]["methods"]["timescale"]["T"] - rows[k]["paper"]["T"] for k in TIME_SCALING_CASES if k in rows
    }
    table["time_scaling_within"] = all(abs(v) <= T_AGREEMENT for v in table["time_scaling_dT"].values())
    table["better_below_paper_f"] = {
        k: min(r["methods"]["slsqp"]["f"], r["methods"]["cmaes"]["f"]) < r["paper"]["f"] for k, r in rows.items()
    }

"""Tables of optimisation results: methods side by side, and ours beside the paper's."""

from __future__ import annotations

BETTER = ("slsqp", "cmaes")


def comparison_lines(results: list[dict], cases) -> list[str]:
    """Per case: every method's f, E, T, evaluations and wall time; whether the best better
    optimiser beats the faithful GA and the time-scaling baseline; and the paper comparison."""
    width = max([6] + [len(result_case_key(r)) + 2 for r in results])
    lines = [f"{'case':<{width}}{'method':<11}{'f':>10}{'E (J)':>10}{'T (s)':>9}{'evals':>9}{'wall (s)':>10}  feasible"]
    by_case: dict[str, dict[str, dict]] = {}
    for r in results:
        key = result_case_key(r)
        by_case.setdefault(key, {})[r["method"]] = r
        e = r["energy"].get(r["energy_measure"], float("nan"))
        lines.append(
            f"{key:<{width}}{r['method']:<11}{r['objective']:10.5f}{e:10.4f}{r['T']:9.4f}"
            f"{r['evaluations']:9d}{r['wall_time']:10.2f}  {'yes' if r['feasible'] else 'NO'}"
        )
    verdicts = []
    for key, runs in by_case.items():
        better = [runs[m] for m in BETTER if m in runs]
        if better and ("ga" in runs or "timescale" in runs):
            best = min(better, key=lambda r: r["objective"])
            parts = [f"{key}: best better optimiser {best['method']} f = {best['objective']:.5f}"]
            for baseline in ("ga", "timescale"):
                if baseline in runs:
                    f = runs[baseline]["objective"]
                    parts.append(f"{'beats' if best['objective'] < f else 'DOES NOT beat'} {baseline} ({f:.5f})")
            verdicts.append(", ".join(parts))
    if verdicts:
        lines += [""] + verdicts
    paper = paper_lines(by_case, cases)
    if paper:
        lines += [""] + paper
    return lines


def result_case_key(result: dict) -> str:
    """The stable name of a result's case (``case_key``; ``case<N>`` for an older result)."""
    return str(result.get("case_key") or f"case{result['case']}")


def paper_lines(by_case: dict, cases) -> list[str]:
    """Ours beside the paper's section 6 table. Our joules are not the paper's (its parameters
    and units are unknown): compare the optimal times, the relative energy change and f."""
    rows = [
        "Beside the paper (its E in its own units; ours in J of this model, absolute work):",
        f"{'case':<5}{'K1/K2':>8} | {'paper E0':>9}{'T opt':>7}{'E opt':>8}{'dE':>8}{'f':>7} |"
        f" {'our E0':>7}{'T opt':>7}{'E opt':>8}{'dE':>8}{'f':>8}  method",
    ]
    for case in cases:
        runs = by_case.get(case.key)
        p = case.paper_optimum  # the paper's E0, T_opt and E_opt, or None
        if not runs or p is None:
            continue
        best = min(runs.values(), key=lambda r: r["objective"])
        k1, k2 = case.weights
        paper_f = k1 * p["E_opt"] / p["E0"] + k2 * p["T_opt"] / case.T0
        E = best["energy"].get(best["energy_measure"], float("nan"))
        rows.append(
            f"{case.number if case.number is not None else case.key:<5}{f'{k1:g}/{k2:g}':>8} | "
            f"{p['E0']:9.2f}{p['T_opt']:7.3f}{p['E_opt']:8.2f}"
            f"{100 * (p['E_opt'] / p['E0'] - 1):+7.1f}%{paper_f:7.3f} | {best['E0']:7.3f}{best['T']:7.3f}"
            f"{E:8.3f}{100 * (E / best['E0'] - 1):+7.1f}%{best['objective']:8.4f}  {best['method']}"
        )
    return rows if len(rows) > 2 else []

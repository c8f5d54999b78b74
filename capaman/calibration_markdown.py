"""The report's section on the calibrated model (``capaman reproduce``): why our table differs
from the paper's, in the calibration report's own words and numbers, then the calibrated table as
text, the GA over its seeds and the cross-validation of the calibrated optima."""

from __future__ import annotations

from validate.report import metric_table

from .calibrated_table import STUCK_F, T_AGREEMENT


def _cell(row: dict) -> str:
    return f"{row['T']:.3f} {100 * row['dE']:+6.1f}% {row['f']:.4f}"


def paper_table_lines(table: dict) -> list[str]:
    """The calibrated table as text: per case, T (s), dE and f of the paper and of each method;
    the GA over its seeds; whether time scaling meets the paper's T and the better optimisers
    beat the paper's f."""
    calibration = table["calibration"]
    methods = [m for m in next(iter(table["cases"].values()))["methods"]] if table["cases"] else []
    names = {"ga": "ga (seed 0)"}
    width = max([14] + [len(c["name"]) + 2 for c in table["cases"].values()])
    lines = [
        f"The paper's table on the model calibrated to the paper's own numbers (gravity {calibration['gravity']:.5f} "
        "m/s^2; 'capaman calibrate'): T (s), dE = E/E0 - 1, f",
        f"{'case':<{width}}| {'paper':<21}" + "".join(f"| {names.get(m, m):<21}" for m in methods),
    ]
    for row in table["cases"].values():
        lines.append(
            f"{row['name']:<{width}}| {_cell(row['paper']):<21}"
            + "".join(f"| {_cell(row['methods'][m]):<21}" for m in methods)
        )
    if table["ga_seeds"] > 1:
        lines += [
            "",
            f"faithful GA (GAOT's ga.m, 200 x 200, uniform first population) over seeds 0-{table['ga_seeds'] - 1}: "
            f"f mean +- sd, median, min - max, runs left above f = {STUCK_F}; the paper's GA",
        ]
        for row in table["cases"].values():
            g = row["ga_seeds"]
            lines.append(
                f"{row['name']:<{width}}{g['mean']:.4f} +- {g['sd']:.4f}  median {g['median']:.4f}  "
                f"{g['min']:.4f} - {g['max']:.4f}  {g['stuck']} of {len(g['f'])} above {STUCK_F}   "
                f"paper {row['paper']['f']:.4f}"
            )
    else:
        lines += ["", "faithful GA over ten seeds: in the full run only (capaman reproduce without --quick)"]
    initial = [row.get("ga_initial", {"f": []}) for row in table["cases"].values()]
    if initial and all(len(g["f"]) for g in initial):
        k = len(initial[0]["f"])
        lines += [
            "",
            f"the GA with the initial trajectory in its first population (--ga-seeding initial) over seed"
            f"{'s 0-' + str(k - 1) if k > 1 else ' 0'}: f mean"
            + (" +- sd" if k > 1 else "")
            + ", min - max, largest control-point change; the paper's GA",
        ]
        for row, g in zip(table["cases"].values(), initial, strict=True):
            sd = f" +- {g['sd']:.4f}" if g["sd"] is not None else ""
            lines.append(
                f"{row['name']:<{width}}{g['mean']:.4f}{sd}  {g['min']:.4f} - {g['max']:.4f}  "
                f"{max(g['shape_change_deg']):.2g} deg   paper {row['paper']['f']:.4f}"
            )
    dT = table["time_scaling_dT"]
    if dT:
        lines += [
            "",
            f"time scaling within {T_AGREEMENT} s of the paper's T on {', '.join(dT)}: "
            f"{'yes' if table['time_scaling_within'] else 'NO'} (dT "
            + ", ".join(f"{v:+.3f}" for v in dT.values())
            + " s)",
        ]
    beaten = table["better_below_paper_f"]
    lines.append(
        "best of SLSQP and CMA-ES below the paper's f on every case: "
        + ("yes" if all(beaten.values()) else "NO: " + ", ".join(k for k, v in beaten.items() if not v))
    )
    return lines


def ga_paragraph(table: dict) -> list[str]:
    """The faithful GA on the calibrated model beside the paper's GA, in words and numbers: GAOT's
    own first population (uniform) and the alternative with the initial trajectory in it."""
    rows = table["cases"]
    names = ", ".join(r["name"] for r in rows.values())
    seed0 = " / ".join(f"{r['methods']['ga']['f']:.4f}" for r in rows.values())
    paper = " / ".join(f"{r['paper']['f']:.4f}" for r in rows.values())
    law = table["report"]["paper_law"]["cases"].values()
    above = [100 * v["E_opt_over_time_scaled_shape"] for v in law]
    text = [
        "**The faithful GA** (GAOT's `ga.m` with its defaults, 200 x 200, its first population uniform in the",
        f"bounds as GAOT's `initializega` draws it; seed 0) gives f = {seed0} for {names}, against the paper's GA",
        f"{paper}.",
    ]
    if table["ga_seeds"] > 1:
        text += [
            f"Over {table['ga_seeds']} seeds its mean f is "
            + " / ".join(f"{r['ga_seeds']['mean']:.4f} (sd {r['ga_seeds']['sd']:.4f})" for r in rows.values())
            + "."
        ]
    initial = [r.get("ga_initial", {"f": []}) for r in rows.values()]
    if initial and all(len(g["f"]) for g in initial):
        k = len(initial[0]["f"])
        change = max(max(g["shape_change_deg"]) for g in initial)
        text += [
            f"With the case's initial trajectory in its first population (`--ga-seeding initial`; over seed"
            f"{'s 0-' + str(k - 1) if k > 1 else ' 0'}) its mean f is "
            + " / ".join(f"{g['mean']:.4f}" for g in initial)
            + ", the best seed of each case the time-scaled initial trajectory's f plus "
            + " / ".join(
                f"{g['min'] - r['methods']['timescale']['f']:+.4f}" for g, r in zip(initial, rows.values(), strict=True)
            )
            + f", its optima within {change:.2g} deg of the initial trajectory's control points."
        ]
    if all(r["methods"]["ga"]["f"] > r["paper"]["f"] for r in rows.values()):
        text += [
            "From GAOT's uniform start the GA stays above the paper's f on every case: the paper's GA either",
            "started from its initial trajectory or searched fewer genes than the 78 free control points per",
            "independent leg and T here",
            "(the paper does not say).",
        ]
    text += [
        f"By the paper's own numbers (above) its GA ended {min(above):.1f}-{max(above):.1f} % of energy above its "
        "initial shape stretched to its own T."
    ]
    return text


def calibration_words(calibration: dict) -> str:
    """' (calibration paper: gravity 1.21563 m/s^2)' where the run is calibrated, else ''."""
    if calibration["name"] == "nominal":
        return ""
    return f" under the **{calibration['name']}** calibration (gravity {calibration['gravity']:.5f} m/s^2)"


def _list(values, fmt: str = "{:.3f}") -> str:
    return " / ".join(fmt.format(v) for v in values)


def paper_calibration_markdown(data: dict, verdicts: dict) -> list[str]:
    """The report's section on the calibrated model: why our table differs from the paper's, in
    the report's own words and numbers, then the calibrated table, the GA over its seeds and the
    cross-validation of the calibrated optima (``verdicts``: ``{key: Verdict}``, the calibrated
    optima's under ``<case key>_calpaper``)."""
    r = data["paper_calibration"]["report"]
    e0 = {row["case"]: row for row in r["E0"]}
    lines = ["## The paper's table on a model calibrated to the paper's own numbers", ""]
    lines += _why_lines(r, {k: c["T"] for k, c in data["cases"].items()})
    lines += _calibration_lines(r, e0)
    lines += _unit_lines(r, e0)
    lines += _implied_lines(r)
    lines += _case3_lines(r)
    return lines + _table_lines(data["paper_calibration"], verdicts)


def _why_lines(r: dict, nominal_T: dict) -> list[str]:
    """Why the table differs from the paper's: A/G of the paper's own table against our model's
    (``r``: the calibration report; ``nominal_T``: the T of each case's validated optimum)."""
    law, ag = r["paper_law"], r["A_over_G"]
    pairs = list(law["pairs"])
    return [
        "**Why the table above differs from the paper's.** For a fixed shape stretched in time, the absolute",
        "work is E(T) = A/T^2 + G: A is the inertial part, G the work against gravity, a floor that no slower",
        "motion goes below. The paper's cases 1 and 4 are one motion at T0 = 0.3 s and 1 s, and so are cases",
        "2 and 5, so the paper's own table gives A and G: A/G = "
        + " and ".join(f"{law['pairs'][k]['A_over_G']:.3f} s^2 (cases {k})" for k in pairs)
        + ". Our nominal model gives "
        + " and ".join(f"{ag['nominal_model'][k]:.3f}" for k in pairs)
        + " s^2: its work is mostly against gravity, so stretching a motion saves little, and its optima",
        "stretch T far less than the paper's (the best optima above: T = " + _list(nominal_T.values()) + " s).",
        "",
    ]


def _calibration_lines(r: dict, e0: dict) -> list[str]:
    """The one fitted parameter (the effective gravity) and the unit factor, with E0's residuals."""
    fit = r["fit"]
    fitted = [e0[n]["residual"] for n in sorted(e0) if e0[n]["in_fit"]]
    return [
        "**The calibration.** Masses cannot move A/G (a common factor leaves it as it is), and every length x L",
        "is, in every ratio, the robot under gravity / L. So one parameter, the effective gravity, is fitted",
        "so that E0(T0 = 0.3 s) / E0(T0 = 1 s) of our initial trajectories equals the paper's: "
        + ", ".join(f"{v['g_eff']:.4f} m/s^2 from cases {k}" for k, v in fit["per_pair"].items())
        + f", jointly **{fit['joint']['g_eff']:.5f} m/s^2** (the same as a CaPaMan {fit['joint']['length_scale']:.2f}"
        f" times the nominal size under {fit['model_gravity']:g} m/s^2). After one overall unit factor,"
        f" {r['unit_factor']:.1f} paper J per model J (fitted on cases 1, 2, 4, 5), E0 of those cases matches",
        "the paper within "
        + f"{100 * max(abs(x) for x in fitted):.2f} % ("
        + ", ".join(f"case {n} {100 * e0[n]['residual']:+.2f} %" for n in sorted(e0))
        + "; case 3 is shown,",
        "not fitted: the paper gives its leg ranges as intervals, not directions). `capaman calibrate` prints",
        "the fit, and `capaman --calibration paper ...` runs any command on this model.",
        "",
    ]


def _unit_lines(r: dict, e0: dict) -> list[str]:
    """The unit hypotheses the calibration report tested, and why each is excluded."""
    pairs = list(r["paper_law"]["pairs"])
    hypothesis_a = next(h for h in r["unit_hypotheses"] if h["hypothesis"].startswith("(a)"))
    return [
        "**The unit hypothesis.** Weight entered as m instead of m g, with masses in grams, explains the paper's",
        "magnitudes with no fitted factor (E0 "
        + ", ".join(f"{100 * v:+.1f} %" for v in hypothesis_a["E0_residual"].values())
        + " for cases 1-5), but not",
        "its A/G ("
        + ", ".join(f"{hypothesis_a['A_over_G'][k]:.3f} s^2" for k in pairs)
        + f") nor E0(1)/E0(4) ({hypothesis_a['E0_1_over_E0_4']:.2f} against the paper's "
        f"{e0[1]['E0_paper'] / e0[4]['E0_paper']:.2f}): excluded. "
        "So are lengths in mm, cm or inches, masses in grams alone and degrees in the rates or the dynamics",
        "(`capaman calibrate` lists each with its figures). The calibration is a fit of the paper's own",
        "ratios, not an explanation of its units.",
        "",
    ]


def _implied_lines(r: dict) -> list[str]:
    """What the paper's own A and G imply of its T and of its optimal energy."""
    ts = dict(r["paper_law"]["cases"])
    return [
        "**What the paper's own numbers imply.** Its T is implied by its own A and G: time scaling of the",
        "initial shape under them gives T* = "
        + _list(v["T_time_scaling"] for v in ts.values())
        + " s for cases "
        + ", ".join(ts)
        + " against its reported "
        + _list((v["T_paper"] for v in ts.values()), "{:g}")
        + " s, so the durations below agreeing with the paper's is no independent evidence. At its own T, the",
        "paper's optimal energy is "
        + _list((100 * v["E_opt_over_time_scaled_shape"] for v in ts.values()), "{:.1f}")
        + " % above what its initial shape stretched to that T would need: by its own numbers, its GA",
        "did not reach plain time scaling.",
        "",
    ]


def _case3_lines(r: dict) -> list[str]:
    """Case 3's directions: the literal one, the best fitting one, and what time scaling saves."""
    directions = r["case3_directions"]
    literal = next(d for d in directions if d["case_file"] == "case3.toml")
    best = next(d for d in directions if d["case_file"] == "case3_fitted.toml")
    return [
        f"**Case 3.** With every leg rising (`case3.toml`, the paper's wording) E0 is "
        f"{100 * literal['residual']:+.1f} % off the paper's; of the eight",
        f"directions of its intervals, leg 1 falling fits best ({100 * best['residual']:+.1f} %, "
        "`capaman_sim/cases/case3_fitted.toml`, optimised below beside",
        "the literal one). At the paper's T = 0.5 s, time scaling saves at most "
        f"{100 * (1 - min(d['E_at_paper_T_over_E0'] for d in directions)):.1f} % in any direction against the paper's "
        f"{100 * (1 - r['case3_paper']['E_opt'] / r['case3_paper']['E0']):.1f} %:",
        "the paper's case 3 needs a change of shape.",
        "",
    ]


def _table_lines(table: dict, verdicts: dict) -> list[str]:
    """The calibrated table, the GA paragraph, the results' links and the calibrated optima's
    figures (none but a sentence when no case of the run has the paper's figures)."""
    if not table["cases"]:
        return ["No case of this run has the paper's figures, so the table is not drawn.", ""]
    lines = [
        "The table: T (s), dE = E/E0 - 1 and f per case, for the paper and each method on the calibrated model",
        "(the GA with seed 0, GAOT's 200 x 200).",
        "",
        "```",
    ]
    lines += table["lines"] + ["```", ""]
    lines += ga_paragraph(table) + [""]
    lines += [
        "Results on the calibrated model: "
        + "; ".join(
            f"{c['name']} " + ", ".join(f"[{m}]({path})" for m, path in c["results"].items())
            for c in table["cases"].values()
        )
        + ".",
        "",
    ]
    keys = [f"{k}_calpaper" for k in table["cases"]]
    lines += [
        "Each case's validated calibrated optimum (the best of its methods within the model's limits), "
        "replayed in MuJoCo on the calibrated model:",
        "",
    ]
    lines += metric_table(
        {k: verdicts[k] for k in keys},
        {f"{k}_calpaper": f"{c['name']} ({c['best_method']})" for k, c in table["cases"].items()},
    )
    lines += [""]
    return lines

"""``capaman optimize`` and ``capaman pareto``: a case's trajectory optimised by one or all
methods, or its energy-time Pareto front."""

from __future__ import annotations

import argparse
from pathlib import Path

from capaman_sim.errors import CapamanError
from capaman_sim.trajectory import DEFAULT_POINTS, DEFAULT_REST
from optimize import METHODS

from ..display import calibration_phrase
from ..outputs import write_json
from ..session import Session, load_cases


def cmd_optimize(args: argparse.Namespace) -> int:
    from optimize.limits import overrides_label, resolve_limits
    from optimize.problem import TrajectoryProblem, check_weights
    from optimize.report import comparison_lines

    methods = list(METHODS) if args.method == "all" else [args.method]
    if args.ga_seeding is not None and "ga" not in methods:
        raise CapamanError(f"--ga-seeding sets the GA's first population; --method {args.method} runs no GA")
    if args.weights is not None:
        check_weights(args.weights)  # not both zero (each is within its limit already)
    limits = limit_overrides(args)
    cases = load_cases(args.case)
    session = Session.start(args)
    rest = args.rest or DEFAULT_REST
    for case in cases:  # refuse an infeasible case before any run
        session.case_target(case, rest=rest)
        limited = resolve_limits(session.params, case, limits)  # ends outside a joint range: one line
        TrajectoryProblem(session.params, case, n_points=DEFAULT_POINTS, rest=rest, limits=limited)
    session.check_outputs({}, cases, folders={"--out": args.out})
    jobs = [
        {
            "case": case.source,
            "case_key": case.key,
            "case_definition": case.to_dict(),
            "method": method,
            "weights": args.weights,
            "seed": args.seed,
            "rest": args.rest,
            "budget": args.budget,
            "measure": args.energy,
            "model": args.model,
            "out": args.out,
            "calibration": session.calibration.to_json(),
            "seeding": args.ga_seeding if method == "ga" else None,
            "limits": limits,
            "limits_label": overrides_label(limits),
        }
        for case in cases
        for method in methods
    ]
    if args.dask:  # workers on other machines get the model's text (calibrated), not a path on this one
        from capaman_sim.recording.portable_model import portable_mjcf

        model_xml, assets = portable_mjcf(session.model_path, session.calibration)
        for job in jobs:
            job.update(model_xml=model_xml, model_assets=assets)
    results = _sweep(args, jobs, [f"{case.name} {method}" for case in cases for method in methods])
    print("\n".join(comparison_lines(results, cases)))
    if args.out:
        print(f"results in {args.out}/")
    return 0


def _sweep(args: argparse.Namespace, jobs: list[dict], names: list[str]) -> list:
    """The results of ``jobs`` (named ``names``, in order), run by :func:`optimize.sweep.run_sweep`
    on --workers or --dask, each noted as it finishes."""
    from optimize.sweep import run_sweep

    from ..progress import Steps

    with Steps("optimize", len(jobs), "runs") as bar:
        bar(0, text=names[0])

        def finished(done, total, job, result):
            bar.note(
                f"[{done}/{total}] {result['case_key']} {result['method']}: f = {result['objective']:.6f} "
                f"in {result['wall_time']:.2f} s ({result['evaluations']} evaluations)"
            )
            bar(done, total, names[done] if done < total else "done")

        return run_sweep(
            jobs, workers=args.workers or 1, dask_address=args.dask, progress=finished, job_progress=bar.note
        )


def cmd_pareto(args: argparse.Namespace) -> int:
    from capaman_sim.cases import load_case
    from capaman_sim.model import custom_model
    from optimize.limits import overrides_label, resolve_limits
    from optimize.methods import run_method
    from optimize.pareto import front_marks, pareto_study
    from optimize.results import settings_suffix
    from validate.plots import plot_front

    from ..progress import Steps

    overrides = limit_overrides(args)
    session = Session.start(args)
    params, calibration = session.params, session.calibration
    case = load_case(args.case)
    session.case_target(case)
    limits = resolve_limits(params, case, overrides)  # one line where the case's ends leave a joint range
    out = Path(args.out)
    session.check_outputs({}, [case], folders={"--out": out})
    with Steps(f"pareto {case.name}", 1, "steps") as bar:
        study = pareto_study(
            params, case, measure=args.energy, seed=args.seed, progress=bar, budget=args.budget, limits=limits
        )
        bar.note(f"pareto {case.name}: our weighted optimum (slsqp)")
        ours = run_method(
            "slsqp",
            params,
            case,
            measure=args.energy,
            seed=args.seed,
            budget=args.budget,
            calibration=calibration,
            limits=limits,
        )
    marks = front_marks(params, case, study, ours)
    settings = {
        "measure": args.energy,
        "budget": args.budget,
        "model": custom_model(args.model),  # a model that is not the default names results
        "calibration": calibration.name,
        "limits_label": overrides_label(overrides),
    }
    stem = f"pareto_{case.key}" + settings_suffix(case, settings) + ("" if args.seed == 0 else f"_seed{args.seed}")
    plot_front(out / f"{stem}.png", study, case, marks)
    study["marks"] = {k: list(v) for k, v in marks.items()}
    study["our_optimum"] = ours.to_json()
    study["calibration"] = calibration.to_json()
    write_json(out / f"{stem}.json", study)
    _print_front(case.name, calibration_phrase(calibration), study)
    print(f"wrote {out / f'{stem}.png'}")
    return 0


def _print_front(name: str, phrase: str, study: dict) -> None:
    hv = study["hypervolume"]
    print(f"{name}: {phrase}hypervolume on (E/E0, T/T0) up to the reference point {tuple(study['reference_point'])}:")
    print(
        f"  epsilon-constraint {hv['epsilon_constraint']:.4f}   NSGA-II {hv['nsga2']:.4f}   "
        f"initial shape time-scaled {hv['time_scaling']:.4f}"
    )
    print(
        f"  evaluations: epsilon-constraint {study['epsilon_constraint']['evaluations']}, "
        f"NSGA-II {study['nsga2']['evaluations']}"
    )
    eps = study["epsilon_constraint"]
    print("  T (s)   min E (J)")
    for T, E in zip(eps["T"], eps["E"], strict=True):
        print(f"  {T:6.3f}  {E:9.4f}")


def limit_overrides(args: argparse.Namespace) -> dict | None:
    """The limit settings of the command line as optimize.limits keywords (SI), checked; None
    when none is given."""
    import numpy as np

    from optimize.limits import overrides_label, positive_bound

    def radians(value, flag: str, unit: str):  # checked in the degrees the user wrote, then SI
        return None if value is None else float(np.radians(positive_bound(value, flag, unit)))

    overrides = {
        "mode": args.limits,
        "max_accel": radians(args.max_accel, "--max-accel", "deg/s^2"),
        "max_jerk": radians(args.max_jerk, "--max-jerk", "deg/s^3"),
        "torque_limit": args.torque_limit,
        "servo_error": args.servo_error,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    overrides_label(overrides)  # one line on a bound that is not positive
    return overrides or None

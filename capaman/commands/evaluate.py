"""``capaman evaluate``: the torques, energies and limit figures of trajectories, analytically."""

from __future__ import annotations

import argparse
import sys

from capaman_sim.errors import CapamanError
from capaman_sim.trajectory import DEFAULT_REST

from ..display import calibration_phrase, case_keys
from ..outputs import write_json
from ..session import Session, Target, load_cases
from ..status import EXIT_FIGURE


def cmd_evaluate(args: argparse.Namespace) -> int:
    session = Session.start(args)
    if args.trajectory is not None and args.case is not None:
        raise CapamanError("give either --case or --trajectory, not both")
    if args.trajectory is None and args.case is None:
        raise CapamanError("give --case N|all|FILE.toml or --trajectory FILE.json")
    # the bounds are checked on the grid evaluated: --samples, else the grid a result file was
    # computed on (checked when it was read), else the default
    if args.trajectory is not None:
        if args.points is not None:
            raise CapamanError(
                f"--points sets N_p of a case's initial trajectory; {args.trajectory} is a trajectory "
                "file, whose own control points apply"
            )
        targets = [session.trajectory_file(args.trajectory, args.T, args.rest, simulated=False, samples=args.samples)]
    else:
        targets = [
            session.case_target(case, args.points, args.T, args.rest, simulated=False, samples=args.samples)
            for case in load_cases(args.case)
        ]
    session.check_outputs({"--json": args.json}, [target.case for target in targets], {"--trajectory": args.trajectory})
    documents, beyond = [], []
    for target in targets:
        document, failures = _evaluate(session, target)
        documents.append(document)
        beyond += failures
    if args.json is not None:
        write_json(args.json, documents[0] if len(documents) == 1 else {"evaluations": documents})
    for line in beyond:  # a trajectory beyond a motor's or a joint's limit: exit 1, naming it
        print(line, file=sys.stderr)
    return EXIT_FIGURE if beyond else 0


def _evaluate(session: Session, target: Target) -> tuple[dict, list[str]]:
    """Evaluate one target, print its summary and limits table; returns its JSON document and a
    line for each limit it goes beyond."""
    from capaman_sim.evaluation import evaluate_trajectory, format_limits, format_summary, limit_figures

    args, params, calibration = session.args, session.params, session.calibration
    evaluation = evaluate_trajectory(params, target.trajectory, target.samples, ranges=False)  # judged below
    phrase = calibration_phrase(calibration)
    print(format_summary(target.title + (f"; {phrase[:-2]}" if phrase else ""), evaluation, args.energy))
    limits = limit_figures(params, evaluation)
    print(format_limits(limits))
    beyond = [f"capaman: {target.title.split(':')[0]}: {figure.describe()}" for figure in limits if not figure.passed]
    if calibration.unit_factor is not None and args.energy != "copper":
        print(
            f"  {args.energy} energy in the paper's units: {evaluation.energy[args.energy]:.6g} J x "
            f"{calibration.unit_factor:.5g} = {calibration.unit_factor * evaluation.energy[args.energy]:.6g}"
        )
    case = target.case
    document = {
        "case": case.number if case is not None else None,
        "energy_measure": args.energy,
        "model": str(session.model_path),
        "rest": target.document.get("rest", args.rest or DEFAULT_REST),
        "calibration": calibration.to_json(),
        **case_keys(case),
    }
    document.update(evaluation.to_json())
    document.update(evaluation.limits_json(params))
    return document, beyond

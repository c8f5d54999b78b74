"""``capaman validate``: cases and trajectory files replayed in MuJoCo, every figure checked, a
report written."""

from __future__ import annotations

import argparse
from pathlib import Path

from capaman_sim.trajectory import DEFAULT_REST

from ..session import Session, case_label, load_cases, refuse_same_keys
from ..status import verdict_status


def cmd_validate(args: argparse.Namespace) -> int:
    from validate.report import run_validation, validation_summary
    from validate.verdict import Verdict

    from ..progress import Steps

    session = Session.start(args)
    cases = load_cases(args.cases) if args.cases is not None else ([] if args.trajectory else load_cases("all"))
    entries, labels, read = [], [], []
    accel = (args.rest or DEFAULT_REST) == "accel"
    for case in cases:
        target = session.case_target(case, rest=args.rest)
        suffix = ("_restaccel", " (rest accel)") if accel else ("", "")
        entries.append((case.key + suffix[0], case.name + suffix[1], target.trajectory))
        labels.append(case_label(case))
    for path in args.trajectory or []:
        target = session.trajectory_file(path)
        entries.append((Path(path).stem, Path(path).stem, target.trajectory))  # the report names it by its stem
        labels.append(f"the trajectory file {path}")
        read.append(target.case)
    refuse_same_keys([(entry[0], label) for entry, label in zip(entries, labels, strict=True)])
    session.check_outputs(
        {}, [*cases, *read], {f"--trajectory {p}": p for p in args.trajectory or []}, folders={"--out": args.out}
    )
    with Steps("validate", 1, "steps") as bar:
        document = run_validation(
            session.model,
            session.params,
            entries,
            args.out,
            convergence=not args.no_convergence,
            model_path=session.model_path,
            progress=bar,
            calibration=session.calibration,
        )
    print("\n".join(validation_summary(document)))
    print(f"report: {Path(args.out) / 'report.md'} (figures and validation.json beside it)")
    return max(
        [verdict_status(c["title"], [Verdict(c["figures"], c["tolerances"])]) for c in document["cases"].values()],
        default=0,
    )

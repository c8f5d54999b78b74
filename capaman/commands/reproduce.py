"""``capaman reproduce``: the main job (:mod:`capaman.reproduce`) run, summarised and judged."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..session import Session, load_cases
from ..status import verdict_status


def cmd_reproduce(args: argparse.Namespace) -> int:
    from capaman_sim.cases import all_cases
    from validate.verdict import Verdict

    from ..progress import Steps
    from ..reproduce import reproduce

    cases = load_cases(args.cases) if args.cases is not None else None  # an empty list is refused
    session = Session.start(args)
    for case in cases or []:  # refuse an infeasible case before any run
        session.case_target(case)
    session.check_outputs({}, cases or all_cases(), folders={"--out": args.out})
    with Steps("reproduce", 1, "steps") as bar:
        data = reproduce(
            args.out, quick=args.quick, model_path=args.model, progress=bar, cases=cases, calibration=args.calibration
        )
    print("\n".join(data["comparison"]))
    print("\n" + "\n".join(data["paper_calibration"]["lines"]))
    print(
        f"\nreport: {Path(args.out) / 'report.md'}"
        + ("" if data["all_passed"] else "  (SOME VALIDATION FIGURES EXCEED THEIR TOLERANCE)")
    )
    status = max(
        [
            verdict_status(f"{c['name']}{label}", [Verdict(v["figures"], v["tolerances"])])
            for c in data["cases"].values()
            for label, v in (("", c["validation"]), (" rest accel", c["rest_accel"]["validation"]))
        ]
        + [
            verdict_status(
                f"{c['name']} (paper calibration)", [Verdict(c["validation"]["figures"], c["validation"]["tolerances"])]
            )
            for c in data["paper_calibration"]["cases"].values()
        ],
        default=0,
    )
    return 0 if data["all_passed"] else max(status, 1)

"""``capaman calibrate``: the paper calibration fitted to the model file as it is, and reported."""

from __future__ import annotations

import argparse

from capaman_sim.errors import CapamanError

from ..outputs import check_outputs, write_json
from ..session import command_inputs, model_path


def cmd_calibrate(args: argparse.Namespace) -> int:
    from capaman_sim.calibration_report import calibration_report, format_calibration_report
    from capaman_sim.model import RobotParameters

    check_outputs({"--json": args.json}, command_inputs(args))
    if args.calibration != "nominal":
        raise CapamanError("calibrate fits the paper calibration to the model file as it is: drop --calibration")
    report = calibration_report(RobotParameters.load(args.model), str(model_path(args)))
    print("\n".join(format_calibration_report(report)))
    if args.json is not None:
        write_json(args.json, report)
    return 0

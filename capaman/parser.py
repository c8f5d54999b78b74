"""The command line's grammar: :func:`build_parser`, one builder per command, and the option
groups several commands share. Each command's parser names its body (``run``, in
:mod:`capaman.commands`); nothing here runs one."""

from __future__ import annotations

import argparse

from capaman_sim.energy import DEFAULT_MEASURE, MEASURES
from capaman_sim.trajectory import DEFAULT_POINTS, EVALUATION_SAMPLES, REST_CONDITIONS
from optimize import METHODS

from .arguments import Parser, dask_address, file_path, integer, limited, method, number, path, seconds, size
from .commands.calibrate import cmd_calibrate
from .commands.evaluate import cmd_evaluate
from .commands.optimize import cmd_optimize, cmd_pareto
from .commands.play import cmd_play
from .commands.replay import cmd_render, cmd_replay
from .commands.reproduce import cmd_reproduce
from .commands.validate import cmd_validate

TARGET_HELP = "case number 1-5, case file (TOML) or trajectory file (JSON)"


def build_parser() -> argparse.ArgumentParser:
    """The ``capaman`` parser: --model and --calibration before or after the command, and the
    nine commands."""
    parser = Parser(prog="capaman", description="CaPaMan trajectory planning and MuJoCo cross-validation.")
    parser.add_argument("--version", action="version", version=_version(), help="print the version and exit")
    _model_options(parser, defaults=True)
    after = Parser(add_help=False)  # the same options after the command
    _model_options(after, defaults=False)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")

    def add_command(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help, parents=[after])

    for add in (
        _evaluate,
        _replay,
        _render,
        _play,
        _validate,
        _optimize,
        _pareto,
        _reproduce,
        _calibrate,
    ):
        add(add_command)
    return parser


def _evaluate(add_command) -> None:
    ev = add_command("evaluate", help="torques and energies of a case's initial trajectory or a trajectory file")
    ev.add_argument("--case", help="case number 1-5, a comma-separated list, 'all', or a case file (TOML, degrees)")
    ev.add_argument("--trajectory", type=path, help="trajectory JSON file (control_points in rad, T in s)")
    _duration_option(ev)
    ev.add_argument(
        "--samples",
        type=limited(integer, "samples"),
        default=None,
        help=f"time samples (default {EVALUATION_SAMPLES}, or the grid a result file was computed on)",
    )
    ev.add_argument(
        "--points",
        type=limited(integer, "points"),
        default=None,
        help=f"N_p interpolation points per leg of a case's initial trajectory (default {DEFAULT_POINTS})",
    )
    _rest_option(ev)
    ev.add_argument(
        "--energy",
        choices=list(MEASURES),
        default=DEFAULT_MEASURE,
        help="the energy measure to mark (all are printed; default %(default)s)",
    )
    ev.add_argument("--json", type=file_path, help="write per-sample results to this JSON file")
    ev.set_defaults(run=cmd_evaluate)


def _replay(add_command) -> None:
    rp = add_command("replay", help="replay a trajectory in MuJoCo and compare with the analytic torques")
    rp.add_argument("target", metavar="CASE_OR_TRAJECTORY", help=TARGET_HELP)
    rp.add_argument(
        "--dt",
        type=limited(seconds, "dt"),
        default=None,
        help="simulation timestep in seconds (default: the model's)",
    )
    _duration_option(rp)
    _rest_option(rp)
    rp.add_argument("--json", type=file_path, help="write per-step results and the summary to this JSON file")
    rp.add_argument("--log", type=file_path, help="write an MCAP log of the feedback-alone run (Foxglove)")
    _video_options(rp)
    rp.set_defaults(run=cmd_replay)


def _render(add_command) -> None:
    rn = add_command("render", help="render a trajectory's MuJoCo replay offscreen")
    rn.add_argument("target", metavar="CASE_OR_TRAJECTORY", help=TARGET_HELP)
    _duration_option(rn)
    _rest_option(rn)
    _video_options(rn, required=True)
    rn.set_defaults(run=cmd_render)


def _play(add_command) -> None:
    pl = add_command("play", help="summarise, render or re-simulate a recorded MCAP log")
    pl.add_argument(
        "log", metavar="RUN.mcap", help="an MCAP log written by 'capaman replay --log' or 'capaman reproduce'"
    )
    _video_options(pl)
    pl.add_argument("--resimulate", action="store_true", help="re-run the simulation from the log and compare")
    pl.set_defaults(run=cmd_play)


def _validate(add_command) -> None:
    va = add_command("validate", help="replay cases in MuJoCo, check every figure, write a report")
    va.add_argument(
        "--cases",
        default=None,
        help="comma-separated case numbers or case files, or 'all' (the default unless --trajectory)",
    )
    va.add_argument(
        "--trajectory",
        type=path,
        action="append",
        metavar="FILE",
        help="a trajectory or optimisation result JSON to validate (repeatable)",
    )
    va.add_argument("--out", type=path, default="out/validation", help="output folder (default %(default)s)")
    va.add_argument("--no-convergence", action="store_true", help="skip the timestep convergence study")
    _rest_option(va)
    va.set_defaults(run=cmd_validate)


def _optimize(add_command) -> None:
    op = add_command("optimize", help="optimise a case's trajectory (eq. 13) by one or all methods")
    op.add_argument("--case", required=True, help="case number 1-5, a comma-separated list, 'all', or a case file")
    op.add_argument(
        "--method",
        default="all",
        type=method,
        metavar="{" + ",".join(METHODS + ("all",)) + "}",
        help="optimiser, or all of them (default all)",
    )
    op.add_argument(
        "--weights",
        type=limited(number, "weights"),
        nargs=2,
        metavar=("K1", "K2"),
        default=None,
        help="weights of E/E0 and T/T0 (default: the case's)",
    )
    _seed_option(op)
    op.add_argument(
        "--budget",
        type=limited(integer, "budget"),
        default=None,
        help="objective evaluations per run (default per method)",
    )
    _energy_option(op)
    _rest_option(op, "of the optimised trajectories")
    op.add_argument(
        "--ga-seeding",
        choices=("uniform", "initial"),
        default=None,
        help="the GA's first population: uniform in the bounds (GAOT's) or with the case's initial "
        "trajectory as one individual (default: uniform under --limits none, initial under the "
        "servo bound, where a uniform draw holds no motion the servo follows)",
    )
    _limit_options(op)
    op.add_argument(
        "--out", type=path, default="out/optimize", help="folder for the result JSON files (default %(default)s)"
    )
    op.add_argument(
        "--workers",
        type=limited(integer, "workers"),
        default=None,
        help="local worker processes (default 1: in this process)",
    )
    op.add_argument(
        "--dask", type=dask_address, default=None, metavar="ADDRESS", help="run the sweep on this Dask scheduler"
    )
    op.set_defaults(run=cmd_optimize)


def _pareto(add_command) -> None:
    pa = add_command("pareto", help="the energy-time Pareto front of a case")
    pa.add_argument("--case", required=True, help="case number 1-5 or a case file")
    _seed_option(pa)
    _energy_option(pa)
    pa.add_argument(
        "--budget",
        type=limited(integer, "budget"),
        default=None,
        metavar="EVALUATIONS",
        help="objective evaluations for each front and for the weighted optimum (default: NSGA-II "
        "100 x 100, SLSQP up to 200 iterations per duration)",
    )
    _limit_options(pa)
    pa.add_argument("--out", type=path, default="out/pareto", help="output folder (default %(default)s)")
    pa.set_defaults(run=cmd_pareto)


def _reproduce(add_command) -> None:
    rq = add_command("reproduce", help="the main job: optimise, replay, validate, log, render, plot, report")
    rq.add_argument("--out", type=path, default="out/reproduce", help="output folder (default %(default)s)")
    rq.add_argument("--quick", action="store_true", help="small budgets, same pipeline (about two minutes)")
    rq.add_argument(
        "--cases",
        default=None,
        help="comma-separated case numbers or case files (TOML), or 'all' (default: the paper's five)",
    )
    rq.set_defaults(run=cmd_reproduce)


def _calibrate(add_command) -> None:
    ca = add_command(
        "calibrate",
        help="fit the model's effective gravity to the paper's own numbers; unit hypotheses; case 3's directions",
    )
    ca.add_argument("--json", type=file_path, help="write the whole fit, every table and figure, to this JSON file")
    ca.set_defaults(run=cmd_calibrate)


def _version() -> str:
    from capaman_sim.versions import versions

    found = versions()
    return f"capaman {found['capaman-sim'] or 'unknown'} (mujoco {found['mujoco']}, Python {found['python']})"


def _model_options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    """--model and --calibration, before the command (with their defaults) or after it (with
    ``defaults`` False: argparse.SUPPRESS, so that an option not repeated there keeps the value
    given before the command)."""
    parser.add_argument(
        "--model",
        type=path,
        default=None if defaults else argparse.SUPPRESS,
        help="MJCF model file (default: $CAPAMAN_MODEL, else models/capaman.xml of this checkout)",
    )
    # capaman_sim.calibration.CALIBRATIONS, written out: importing it here would import mujoco
    parser.add_argument(
        "--calibration",
        choices=("nominal", "paper"),
        default="nominal" if defaults else argparse.SUPPRESS,
        help="the model every command runs on: nominal (the model file as it is, the default) or "
        "paper (its gravity fitted to the paper's own E0 pairs, see 'capaman calibrate'); "
        "results, logs and reports record it, and 'play' uses the log's own model",
    )


def _duration_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--T", type=limited(seconds, "T"), default=None, help="duration in seconds (time-scales the trajectory)"
    )


def _seed_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=limited(integer, "seed"), default=0, help="random seed (default %(default)s)")


def _energy_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--energy", choices=list(MEASURES), default=DEFAULT_MEASURE, help="energy measure E (default %(default)s)"
    )


def _rest_option(parser: argparse.ArgumentParser, what: str = "of a case's initial trajectory") -> None:
    parser.add_argument(
        "--rest",
        choices=REST_CONDITIONS,
        default=None,
        help=f"end condition {what}: velocity (zero end rates, the paper's; the default) or accel "
        "(zero end rates and accelerations, which a servo can follow from rest)",
    )


def _video_options(parser: argparse.ArgumentParser, required: bool = False) -> None:
    # the defaults are capaman_sim.recording.rendering's, written out: importing it here would
    # import mujoco before the OpenGL backend is chosen
    parser.add_argument(
        "--video",
        type=file_path,
        required=required,
        metavar="OUT",
        help="write a video: OUT.mp4, OUT.gif, OUT.png (one still, the end pose) or a numbered "
        "pattern such as frames/f_%%04d.png (every frame)" + ("" if required else " (default none)"),
    )
    parser.add_argument(
        "--speed",
        type=limited(number, "speed"),
        default=None,
        metavar="FRACTION",
        help="playback speed as a fraction of real time: 0.1 shows one simulated second in ten "
        "(default: the fastest of 1, 0.5, 0.2, 0.1, 0.05, ... that shows the motion for at least 3 s)",
    )
    parser.add_argument(
        "--fps",
        type=limited(number, "fps"),
        default=None,
        help="video frames per second on screen (default 30, 25 for a GIF)",
    )
    parser.add_argument(
        "--size", type=size, default=(640, 480), metavar="WxH", help="video frame size in pixels (default 640x480)"
    )


def _limit_options(parser: argparse.ArgumentParser) -> None:
    """--limits, --max-accel, --max-jerk, --torque-limit, --servo-error (optimize.limits; degrees
    here, SI inside)."""
    parser.add_argument(
        "--limits",
        choices=("model", "none"),
        default=None,
        help="the robot's limits the optimiser honours: model (its motor torques, joint ranges and "
        "the servo's acceleration bound; the default) or none (the paper's problem: the angle "
        "bounds only)",
    )
    parser.add_argument(
        "--max-accel",
        type=number,
        default=None,
        metavar="DEG/S^2",
        help="peak crank acceleration bound in deg/s^2 ('inf' relaxes it; default: the servo "
        "bound, 500 rad/s^2, with --limits model)",
    )
    parser.add_argument(
        "--max-jerk",
        type=number,
        default=None,
        metavar="DEG/S^3",
        help="peak crank jerk bound in deg/s^3 (default none)",
    )
    parser.add_argument(
        "--torque-limit",
        type=number,
        default=None,
        metavar="NM",
        help="|tau| bound of every crank motor in N m (default: the model's motor limits)",
    )
    parser.add_argument(
        "--servo-error",
        type=number,
        default=None,
        metavar="NM",
        help="bound on the reference servo's predicted RMS torque error from the plan's jerk steps, "
        "N m ('inf' relaxes it; default 0.35 %% of tau_ref with --limits model)",
    )

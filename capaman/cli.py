"""``capaman`` command line. Degrees appear only here and in case files; everything inside is SI.

Every user error ends as one line on stderr, ``capaman: error: ...``, and exit status 2. The
command is the one place that wires the packages together: ``capaman_sim`` (the analytic core,
its MuJoCo simulation and recording), ``optimize`` and ``validate``. They are imported inside the
commands, after the OpenGL backend for rendering has been settled (MuJoCo reads ``MUJOCO_GL``
when it is first imported).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
from pathlib import Path

from capaman_sim.energy import DEFAULT_MEASURE, MEASURES
from capaman_sim.errors import CapamanError
from capaman_sim.fileio import Terminated
from capaman_sim.trajectory import DEFAULT_POINTS, DEFAULT_REST, EVALUATION_SAMPLES, REST_CONDITIONS
from optimize import METHODS

EXIT_FIGURE = 1  # a validation figure exceeds its tolerance
EXIT_USAGE = 2  # bad input or a failed run
EXIT_TERMINATED = 128 + 15  # stopped by SIGTERM, as a shell reports it


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump)."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"capaman: error: {message} (see '{self.prog} --help')\n")


def _integer(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    return value


def _float(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None


def _seconds(text: str) -> float:
    return _float(text, "a number of seconds")


def _number(text: str) -> float:
    return _float(text, "a number")


def _limited(parse, limit: str):
    """An argparse type: ``parse`` the text, then refuse it outside limit ``limit`` of
    :data:`capaman_sim.limits.LIMITS` (argparse prints the option, then this message)."""
    from capaman_sim.limits import LIMITS, limit_text

    def convert(text: str):
        value = parse(text)
        if not (math.isfinite(value) and LIMITS[limit].low <= value <= LIMITS[limit].high):
            raise argparse.ArgumentTypeError(
                f"{text} is outside the limit {limit_text(limit)} ({LIMITS[limit].reason})"
            )
        return value

    convert.__name__ = parse.__name__  # argparse names the type in its messages
    return convert


def _path(text: str) -> str:
    """A file or folder path (an argparse type): an empty one names nothing and is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path")
    return text


def _dask_address(text: str) -> str:
    """A Dask scheduler address (an argparse type): an empty one would silently run locally."""
    if not text.strip() or not text.isprintable():
        raise argparse.ArgumentTypeError(f"{text!r} is not a scheduler address (such as tcp://127.0.0.1:8786)")
    return text.strip()


def _file_path(text: str) -> str:
    """An output file's path (an argparse type): not empty, and not a folder's name (a trailing
    separator would be dropped by ``pathlib`` and the file written beside it, or over a file)."""
    text = _path(text)
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"'{text}' names a folder (it ends in '/'), not a file")
    return text


def _method(text: str) -> str:
    """An optimiser name of :data:`optimize.METHODS`, or 'all' (a closed set)."""
    if text not in METHODS + ("all",):
        raise argparse.ArgumentTypeError(f"unknown method '{text}' (choose from {', '.join(METHODS)} or all)")
    return text


def _cases_arg(text: str) -> list[str]:
    """'all', one case, or a comma-separated list of cases."""
    from capaman_sim.cases import CASE_NUMBERS

    if text.strip().lower() == "all":
        return [str(n) for n in CASE_NUMBERS]
    return [part.strip() for part in text.split(",") if part.strip()] or [text]


def _load_cases(text: str) -> list:
    """The cases of a --case/--cases list (:func:`_cases_arg`), refused when two share a key:
    the key names every file and report entry of a case, so one would overwrite the other."""
    from capaman_sim.cases import load_case

    cases = [load_case(spec) for spec in _cases_arg(text)]
    _refuse_same_keys([(case.key, _case_label(case)) for case in cases])
    return cases


def _case_label(case) -> str:
    """'case 1' for one of the package's case files, else 'the case file PATH'."""
    from capaman_sim.cases import packaged_case_file

    packaged = packaged_case_file(case.key)
    if case.file is None or (packaged is not None and Path(case.file).resolve() == packaged):
        return case.name
    return f"the case file {case.file}"


def _refuse_same_keys(entries) -> None:
    """Refuse (key, label) entries of one run in which two share a key."""
    seen = {}
    for key, label in entries:
        if key in seen:
            if seen[key] == label:
                raise CapamanError(f"{label} is given twice")
            raise CapamanError(
                f"{seen[key]} and {label} both have the key '{key}', which names their results and "
                "report entries: give each its own name"
            )
        seen[key] = label


def _inputs(args, cases=(), files: dict | None = None) -> dict:
    """What a command reads, {what: path}, for the check that no output overwrites it: the model
    file (the default one too), the file of every case read (the package's own too) and
    ``files`` ({option: path or None})."""
    inputs = {"--model": _model_path(args)}
    inputs.update({f"the case file of {case.name}": case.file for case in cases if case is not None and case.file})
    inputs.update(files or {})
    return inputs


def cmd_evaluate(args) -> int:
    from capaman_sim.evaluation import evaluate_trajectory, format_limits, format_summary, limit_figures
    from capaman_sim.trajectory import check_bounds

    _, params, calibration = _calibrated(args)
    if args.trajectory is not None and args.case is not None:
        raise CapamanError("give either --case or --trajectory, not both")
    if args.trajectory is None and args.case is None:
        raise CapamanError("give --case N|all|FILE.toml or --trajectory FILE.json")
    if args.trajectory is not None:
        if args.points is not None:
            raise CapamanError(
                f"--points sets N_p of a case's initial trajectory; {args.trajectory} is a trajectory "
                "file, whose own control points apply"
            )
        targets = [(args.trajectory, trajectory_file(args.trajectory, duration=args.T, rest=args.rest))]
    else:
        targets = [
            (case.name, case_trajectory(case, args.points, args.T, args.rest)) for case in _load_cases(args.case)
        ]
    _check_outputs(
        {"--json": args.json}, _inputs(args, [target[0] for _, target in targets], {"--trajectory": args.trajectory})
    )
    documents, beyond = [], []
    for spec, (case, trajectory, title, source) in targets:
        _warn_other_calibration(source, calibration, spec)
        # a result file says which grid its energies were computed on (checked when it was read):
        # use the same by default
        samples = args.samples or (source.get("settings") or {}).get("samples") or EVALUATION_SAMPLES
        if case is not None:
            check_bounds(trajectory, case.lower, case.upper, samples)
        evaluation = evaluate_trajectory(params, trajectory, samples, ranges=False)  # ranges: judged below
        print(
            format_summary(
                title + (f"; {_calibration_phrase(calibration)[:-2]}" if _calibration_phrase(calibration) else ""),
                evaluation,
                args.energy,
            )
        )
        limits = limit_figures(params, evaluation)
        print(format_limits(limits))
        beyond += [f"capaman: {title.split(':')[0]}: {figure.describe()}" for figure in limits if not figure.passed]
        if calibration.unit_factor is not None and args.energy != "copper":
            print(
                f"  {args.energy} energy in the paper's units: {evaluation.energy[args.energy]:.6g} J x "
                f"{calibration.unit_factor:.5g} = {calibration.unit_factor * evaluation.energy[args.energy]:.6g}"
            )
        document = {
            "case": case.number if case is not None else None,
            "energy_measure": args.energy,
            "model": str(_model_path(args)),
            "rest": source.get("rest", args.rest or DEFAULT_REST),
            "calibration": calibration.to_json(),
            **_case_keys(case),
        }
        document.update(evaluation.to_json())
        document.update(evaluation.limits_json(params))
        documents.append(document)
    if args.json is not None:
        _write_json(args.json, documents[0] if len(documents) == 1 else {"evaluations": documents})
    for line in beyond:  # a trajectory beyond a motor's or a joint's limit: exit 1, naming it
        print(line, file=sys.stderr)
    return EXIT_FIGURE if beyond else 0


def _case_keys(case) -> dict:
    """What a document says of its case: ``case_key`` and the full ``case_definition``."""
    return {} if case is None else {"case_key": case.key, "case_definition": case.to_dict()}


def _write_json(path, document) -> None:
    from capaman_sim.fileio import write_json

    write_json(path, document)
    print(f"wrote {path}")


def _check_outputs(outputs: dict, inputs: dict | None = None, folders: dict | None = None) -> None:
    """Before a long run: every output file ({option: path or None}) and folder can be written,
    and none of them names an input ({option: path or None}) or another output."""
    from capaman_sim.fileio import check_writable, check_writable_dir, refuse_same_paths

    refuse_same_paths({**outputs, **(folders or {})}, inputs)
    for option, path in outputs.items():
        if not path:
            continue
        if option == "--video":
            _check_video_path(path)
        if option == "--video" and Path(path).suffix.lower() not in (".mp4", ".gif", ".png"):
            raise CapamanError(f"--video must end in .mp4, .gif or .png, got '{Path(path).name}'")
        if option == "--video" and _numbered(path):  # a numbered series, written into its folder (made)
            check_writable_dir(Path(path).parent)
            check_writable(Path(str(path) % 0))
        else:  # a JSON document may go to a device or FIFO (/dev/null, /dev/stdout); logs and videos not
            check_writable(path, stream_ok=option == "--json")
    for path in (folders or {}).values():
        if path:
            check_writable_dir(path)


_CONVERSION = re.compile(r"%(?:%|0?([0-9]{0,3})d|.?)")
MAX_FRAME_DIGITS = 12  # the widest frame number of a numbered PNG pattern (f_%012d.png)


def _check_video_path(path) -> None:
    """Refuse a --video path whose printf fields are not one frame number of at most
    :data:`MAX_FRAME_DIGITS` digits (``f_%2000000000d.png`` would build a 2 GB name), and an MP4
    when ffmpeg, which encodes it, cannot be found."""
    name = Path(path).name
    fields = [m for m in _CONVERSION.finditer(name) if m.group(0) != "%%"]
    if fields and (
        len(fields) > 1 or fields[0].group(0)[-1:] != "d" or int(fields[0].group(1) or 0) > MAX_FRAME_DIGITS
    ):
        raise CapamanError(
            f"--video {name!r}: a numbered PNG pattern takes one integer field of at most "
            f"{MAX_FRAME_DIGITS} digits, such as frame_%04d.png"
        )
    if Path(path).suffix.lower() == ".mp4":
        import shutil

        import imageio_ffmpeg

        try:
            exe = imageio_ffmpeg.get_ffmpeg_exe()
        except RuntimeError:
            exe = None
        if exe is None or not (os.path.isfile(exe) or shutil.which(exe)):
            raise CapamanError(
                f"--video {name}: an MP4 needs ffmpeg, which is not found"
                + (f" (IMAGEIO_FFMPEG_EXE={exe})" if exe else "")
                + ": install imageio-ffmpeg, or write .gif or .png"
            )


def _numbered(path) -> bool:
    """A numbered PNG pattern such as frames/f_%04d.png (rendering writes one file per frame)."""
    try:
        return str(path) % 0 != str(path)
    except (TypeError, ValueError):
        return False


def resolve_trajectory(spec: str, n_points: int | None = None, duration=None, rest: str | None = None):
    """A case (number, name or TOML file: its initial trajectory, with the end condition
    ``rest``, default the paper's) or a trajectory JSON file (its own end conditions; ``rest``
    must then be None). Returns (case or None, trajectory, title, the trajectory file's document
    or {})."""
    from capaman_sim.cases import load_case

    if str(spec).lower().endswith(".json"):
        return trajectory_file(spec, duration, rest)
    return case_trajectory(load_case(spec), n_points, duration, rest)


def trajectory_file(spec, duration=None, rest: str | None = None):
    """:func:`resolve_trajectory` of a trajectory JSON file, whatever its name."""
    from capaman_sim.trajectory import load_trajectory

    if rest is not None:
        raise CapamanError(
            f"--rest shapes a case's initial trajectory; {spec} is a trajectory file, whose own end conditions apply"
        )
    trajectory, document = load_trajectory(spec)
    case = _document_case(document, spec)
    if duration is not None:
        trajectory = trajectory.with_duration(duration)
    return case, trajectory, f"trajectory {spec}", document


def case_trajectory(case, n_points: int | None = None, duration=None, rest: str | None = None):
    """:func:`resolve_trajectory` of a loaded case: its initial trajectory."""
    n_points = DEFAULT_POINTS if n_points is None else n_points
    rest = rest or DEFAULT_REST
    return (
        case,
        case.initial_trajectory(n_points=n_points, duration=duration, rest=rest),
        f"{case.name}: {case.title}, initial trajectory{', rest accel' if rest == 'accel' else ''}",
        {},
    )


def _document_case(document: dict, spec) -> object | None:
    """The case a trajectory file belongs to: its ``case_definition`` (what every result carries,
    so a result of any case file can be evaluated and replayed back), else its ``case`` (a number
    or key of the paper's cases), else None."""
    from capaman_sim.cases import case_from_dict, load_case
    from capaman_sim.errors import CaseError

    definition = document.get("case_definition")
    if definition is not None:
        if not isinstance(definition, dict):
            raise CaseError(f"trajectory file {spec}: 'case_definition' must be a JSON object")
        key = document.get("case_key")
        name = f"{key}.toml" if isinstance(key, str) and key and "/" not in key else f"{Path(spec).stem}.toml"
        try:
            return case_from_dict(definition, name)
        except CaseError as exc:
            raise CaseError(f"trajectory file {spec}: {str(exc).replace(f'case file {name}: ', '')}") from None
    case = document.get("case")
    if case is None:
        return None
    if isinstance(case, bool) or not isinstance(case, (int, str)):
        raise CaseError(f"trajectory file {spec}: 'case' must be a case number or name, got {case!r}")
    return load_case(case)


def _size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    from capaman_sim.limits import LIMITS, limit_text

    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an image size WIDTHxHEIGHT: {text!r}") from None
    limit = LIMITS["video_pixels"]
    if not (limit.low <= width <= limit.high and limit.low <= height <= limit.high):
        raise argparse.ArgumentTypeError(
            f"{text} is outside the limit {limit_text('video_pixels')} ({LIMITS['video_pixels'].reason})"
        )
    return width, height


def _video_label(case, method) -> str:
    """The overlay's label: 'case 1, slsqp optimum' or 'case 1, initial trajectory'."""
    what = "initial trajectory" if method in (None, "", "initial") else f"{method} optimum"
    return f"{case}, {what}" if case else what


def _replay_progress(label, steps: int, runs: int):
    """A :class:`capaman.progress.Steps` over every simulation step of ``runs`` runs, fed as the
    ``progress(mode, fraction)`` of :func:`~capaman_sim.simulation.replay.replay_trajectory`."""
    from .progress import Steps

    bar = Steps(label, steps * runs, "steps")
    return bar, lambda mode, fraction: bar(round(fraction * steps * runs), text=mode)


def _custom_model(args):
    """The --model file when it is not the default model (a setting that names results), else None."""
    from capaman_sim.model import custom_model

    return custom_model(args.model)


def _model_path(args) -> Path:
    from capaman_sim.model import default_model_path

    return Path(args.model) if args.model else default_model_path()


def _calibrated(args):
    """(compiled model, RobotParameters, Calibration) of --model under --calibration
    (:func:`capaman_sim.calibration.calibrated_parameters`, the one derivation)."""
    from capaman_sim.calibration import calibrated_parameters

    return calibrated_parameters(args.model, args.calibration)


def _warn_other_calibration(document: dict, calibration, spec) -> None:
    """A warning on stderr when a result file was made on another calibration than this run's."""
    recorded = ((document or {}).get("settings") or {}).get("calibration")
    name = recorded.get("name") if isinstance(recorded, dict) else None
    if isinstance(name, str) and name != calibration.name:
        print(
            f"capaman: warning: {spec} was made with --calibration {name[:20]}; this run uses "
            f"--calibration {calibration.name}",
            file=sys.stderr,
        )


def cmd_replay(args) -> int:
    from capaman_sim.evaluation import SIMULATION_CHECK_SAMPLES, check_trajectory
    from capaman_sim.limits import check_steps
    from capaman_sim.simulation.replay import ReplaySettings, SimulationDiverged, replay_trajectory, simulation_times
    from capaman_sim.trajectory import check_bounds
    from validate.verdict import check_outlasts_window, format_verdict, judge, partial_document, replay_document

    model, params, calibration = _calibrated(args)
    case, trajectory, title, document = resolve_trajectory(args.target, duration=args.T, rest=args.rest)
    _warn_other_calibration(document, calibration, args.target)
    check_trajectory(params, trajectory)
    if case is not None:
        check_bounds(trajectory, case.lower, case.upper, SIMULATION_CHECK_SAMPLES)
    settings = ReplaySettings(timestep=args.dt)
    resolved = settings.resolved(model)
    check_steps(float(trajectory.duration), resolved.timestep, resolved.settle, "the replay")
    check_outlasts_window(model, params, trajectory, settings)  # before anything is simulated
    _check_outputs(
        {"--json": args.json, "--log": args.log, "--video": args.video},
        _inputs(args, [case], {"the trajectory file": args.target if document else None}),
    )
    recorder = None
    if args.log:
        from capaman_sim.recording.logs import replay_log
        from capaman_sim.recording.portable_model import portable_mjcf

        model_xml, assets = portable_mjcf(_model_path(args), calibration)  # compiles to the very model that runs
        log = replay_log(
            args.log,
            model,
            model_xml,
            trajectory,
            settings,
            case.key if case is not None else None,
            document.get("method", "initial"),
            args.target,
            assets,
            calibration,
        )
        recorder = log.recording
    steps = len(simulation_times(float(trajectory.duration), resolved.timestep))
    bar, progress = _replay_progress(f"replay {title.split(':')[0]}", steps, 3)
    try:
        replays = replay_trajectory(model, params, trajectory, settings, progress=progress, recorder=recorder)
    except SimulationDiverged as exc:
        if args.json is not None:
            _write_json(args.json, partial_document(exc.replay, str(exc)))
        raise
    finally:
        bar.close()
    verdict = judge(replays, _model_path(args))
    dt = replays.settings.timestep
    print(
        format_verdict(
            f"{title}; {_calibration_phrase(calibration)}"
            f"replay at dt = {1e3 * dt:g} ms ({mujoco_integrator(model)}), "
            f"{len(replays.plan.t)} steps, start window {1e3 * verdict.figures['start_window']:.1f} ms "
            "left out of the feedback-alone torque and tracking figures",
            verdict,
        )
    )
    if args.json is not None:
        output = replay_document(replays, verdict)
        output["case"] = case.number if case is not None else None
        output["calibration"] = calibration.to_json()
        output.update(_case_keys(case))
        _write_json(args.json, output)
    if args.log:
        print(f"wrote {args.log} ({len(replays.plan.t)} steps)")
    if args.video:
        _render(
            model,
            replays.feedback.t,
            replays.feedback.qpos,
            args,
            _video_label(case.name if case else "", document.get("method")),
        )
    return _verdict_status(title.split(";")[0], [verdict])


def _calibration_phrase(calibration) -> str:
    """'calibration paper (g = ...), ' for a calibrated model; '' for the nominal one."""
    return "" if calibration.name == "nominal" else f"calibration {calibration.describe()}, "


def mujoco_integrator(model) -> str:
    import mujoco

    return mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")


def _verdict_status(title: str, verdicts) -> int:
    """0 when every verdict passed (``all_passed``); else each failing figure and what to try on
    stderr, and :data:`EXIT_FIGURE`. The status follows ``all_passed`` alone, never the lines."""
    from validate.verdict import failure_lines

    failing = [verdict for verdict in verdicts if not verdict.all_passed]
    for verdict in failing:
        lines = failure_lines(verdict) or [
            "figures "
            + ", ".join(f"'{key}'" for key, ok in verdict.passed.items() if not ok)
            + " exceed their tolerances"
        ]
        for line in lines:
            print(f"capaman: {title}: {line}", file=sys.stderr)
    return EXIT_FIGURE if failing else 0


def _render(model, t, qpos, args, label: str) -> None:
    """Render ``qpos`` at times ``t`` to ``args.video`` with the video options, and say what was
    written."""
    from capaman_sim.recording.rendering import describe_written, render_states

    from .progress import Steps

    with Steps(f"render {Path(args.video).name}", 1, "frames") as bar:
        info = render_states(
            model,
            t,
            qpos,
            args.video,
            fps=args.fps,
            size=args.size,
            speed=args.speed,
            label=label,
            progress=lambda done, total: bar(done, total),
        )
    print(f"wrote {describe_written(info)}")


def cmd_render(args) -> int:
    from capaman_sim.evaluation import check_trajectory
    from capaman_sim.simulation.replay import dynamic_replay

    model, params, calibration = _calibrated(args)
    case, trajectory, _, document = resolve_trajectory(args.target, duration=args.T, rest=args.rest)
    _warn_other_calibration(document, calibration, args.target)
    check_trajectory(params, trajectory)
    _check_outputs(
        {"--video": args.video}, _inputs(args, [case], {"the trajectory file": args.target if document else None})
    )
    run = dynamic_replay(model, params, trajectory, "feedback")
    _render(model, run.t, run.qpos, args, _video_label(case.name if case else "", document.get("method")))
    return 0


def cmd_play(args) -> int:
    from capaman_sim.recording.playback import (
        log_summary,
        model_from_log,
        open_replay_log,
        recorded_states,
        resimulate,
        resimulation_inputs,
    )
    from validate.verdict import log_start_window, recorded_torque_agreement

    _check_outputs({"--video": args.video}, {"the log": args.log})
    if args.calibration != "nominal":
        print("capaman: note: play runs on the log's own model, whatever --calibration says", file=sys.stderr)
    log = open_replay_log(args.log)
    if args.resimulate:
        resimulation_inputs(log)  # a crafted setting is refused before anything is compiled or run
    if log.truncated:
        print(f"capaman: warning: {log.path} is truncated: {log.problem}; playing what is complete", file=sys.stderr)
    summary = log_summary(log)
    state_count = summary["topics"]["/capaman/state"]["messages"]
    print(
        f"{log.path}: {summary['duration']:.4f} s recorded, {state_count} steps"
        + (" (truncated)" if log.truncated else "")
    )
    for topic, info in summary["topics"].items():
        print(f"  {topic:<18} {info['messages']:7d} messages  {info['schema']}")
    print(f"  attachments: {', '.join(summary['attachments'])}")
    meta = summary["metadata"]
    if meta:
        print(
            f"  case {meta.get('case') or '-'}, method {meta.get('method', '?')}, timestep {meta.get('timestep')} s, "
            f"integrator {meta.get('integrator')}, kp {meta.get('kp')}, kv {meta.get('kv')}, "
            f"calibration {meta.get('calibration') or 'not recorded'}"
            + (f" (g = {meta['calibration_gravity']} m/s^2)" if meta.get("calibration_gravity") else "")
        )
    torque = recorded_torque_agreement(log, log_start_window(log)) if meta else None
    if torque is not None:
        after = torque["rms_rel_sim_vs_analytic"]
        after = "-" if after is None else f"{after:.2e}"
        print(
            f"  torque agreement: RMS(tau_sim - tau_analytic)/RMS(tau_analytic) = {after} after the start "
            f"window ({torque['rms_rel_sim_vs_analytic_whole']:.2e} whole run); inverse vs analytic "
            f"{torque['max_rel_inverse_vs_analytic']:.1e}; max loop violation {torque['max_loop_violation']:.1e} m"
        )
    if args.video:
        model = model_from_log(log)
        t, qpos, _ = recorded_states(log, model)
        case = re.sub(r"^case(\d+)$", r"case \1", str(meta.get("case") or ""))  # the key case3 -> case 3
        _render(model, t, qpos, args, _video_label(case, meta.get("method")))
    if args.resimulate:
        difference = resimulate(log)
        print(
            f"  re-simulated {difference['steps_compared']} steps from the log alone: max |qpos difference| = "
            f"{difference['max_abs_qpos_difference']:.3e}, max |qvel difference| = "
            f"{difference['max_abs_qvel_difference']:.3e}"
        )
    return 0


def cmd_validate(args) -> int:
    from capaman_sim.evaluation import SIMULATION_CHECK_SAMPLES, check_trajectory
    from capaman_sim.trajectory import check_bounds
    from validate.report import run_validation, validation_summary
    from validate.verdict import Verdict

    model, params, calibration = _calibrated(args)
    cases = _load_cases(args.cases) if args.cases is not None else ([] if args.trajectory else _load_cases("all"))
    entries, labels, read = [], [], []
    for case in cases:
        _, trajectory, _, _ = case_trajectory(case, rest=args.rest)
        check_trajectory(params, trajectory)
        accel = (args.rest or DEFAULT_REST) == "accel"
        entries.append(
            (case.key + ("_restaccel" if accel else ""), case.name + (" (rest accel)" if accel else ""), trajectory)
        )
        labels.append(_case_label(case))
    for path in args.trajectory or []:
        case, trajectory, _, document = trajectory_file(path)
        _warn_other_calibration(document, calibration, path)
        check_trajectory(params, trajectory)
        if case is not None:
            check_bounds(trajectory, case.lower, case.upper, SIMULATION_CHECK_SAMPLES)
        entries.append((Path(path).stem, Path(path).stem, trajectory))  # the report names it by its file's stem
        labels.append(f"the trajectory file {path}")
        read.append(case)
    _refuse_same_keys([(entry[0], label) for entry, label in zip(entries, labels, strict=True)])
    _check_outputs(
        {},
        _inputs(args, cases + read, {f"--trajectory {p}": p for p in args.trajectory or []}),
        folders={"--out": args.out},
    )
    from .progress import Steps

    with Steps("validate", 1, "steps") as bar:
        document = run_validation(
            model,
            params,
            entries,
            args.out,
            convergence=not args.no_convergence,
            model_path=_model_path(args),
            progress=bar,
            calibration=calibration,
        )
    print("\n".join(validation_summary(document)))
    print(f"report: {Path(args.out) / 'report.md'} (figures and validation.json beside it)")
    return max(
        [_verdict_status(c["title"], [Verdict(c["figures"], c["tolerances"])]) for c in document["cases"].values()],
        default=0,
    )


def cmd_optimize(args) -> int:
    from capaman_sim.evaluation import check_trajectory
    from capaman_sim.trajectory import DEFAULT_POINTS
    from optimize.problem import TrajectoryProblem, check_weights
    from optimize.report import comparison_lines
    from optimize.sweep import run_sweep

    methods = list(METHODS) if args.method == "all" else [args.method]
    if args.ga_seeding is not None and "ga" not in methods:
        raise CapamanError(f"--ga-seeding sets the GA's first population; --method {args.method} runs no GA")
    if args.weights is not None:
        check_weights(args.weights)  # not both zero (each is within its limit already)
    from optimize.limits import overrides_label, resolve_limits

    limits = _limit_overrides(args)
    cases = _load_cases(args.case)
    _, params, calibration = _calibrated(args)
    for case in cases:  # refuse an infeasible case before any run
        check_trajectory(params, case.initial_trajectory(rest=args.rest or DEFAULT_REST))
        TrajectoryProblem(
            params,
            case,
            n_points=DEFAULT_POINTS,
            rest=args.rest or DEFAULT_REST,
            limits=resolve_limits(params, case, limits),
        )  # ends outside a joint range: one line
    _check_outputs({}, _inputs(args, cases), folders={"--out": args.out})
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
            "calibration": calibration.to_json(),
            "seeding": args.ga_seeding if method == "ga" else None,
            "limits": limits,
            "limits_label": overrides_label(limits),
        }
        for case in cases
        for method in methods
    ]
    if args.dask:  # workers on other machines get the model's text (calibrated), not a path on this one
        from capaman_sim.recording.portable_model import portable_mjcf

        model_xml, assets = portable_mjcf(_model_path(args), calibration)
        for job in jobs:
            job.update(model_xml=model_xml, model_assets=assets)

    from .progress import Steps

    names = [f"{case.name} {method}" for case in cases for method in methods]  # the jobs' order
    with Steps("optimize", len(jobs), "runs") as bar:
        bar(0, text=names[0])

        def finished(done, total, job, result):
            bar.note(
                f"[{done}/{total}] {result['case_key']} {result['method']}: f = {result['objective']:.6f} "
                f"in {result['wall_time']:.2f} s ({result['evaluations']} evaluations)"
            )
            bar(done, total, names[done] if done < total else "done")

        results = run_sweep(
            jobs, workers=args.workers or 1, dask_address=args.dask, progress=finished, job_progress=bar.note
        )
    print("\n".join(comparison_lines(results, cases)))
    if args.out:
        print(f"results in {args.out}/")
    return 0


def cmd_pareto(args) -> int:
    from capaman_sim.cases import load_case
    from capaman_sim.evaluation import check_trajectory
    from optimize.limits import overrides_label, resolve_limits
    from optimize.methods import run_method
    from optimize.pareto import front_marks, pareto_study, plot_front
    from optimize.results import settings_suffix

    limits = _limit_overrides(args)
    _, params, calibration = _calibrated(args)
    case = load_case(args.case)
    check_trajectory(params, case.initial_trajectory())
    limits = resolve_limits(params, case, limits)  # one line where the case's ends leave a joint range
    out = Path(args.out)
    _check_outputs({}, _inputs(args, [case]), folders={"--out": out})
    from .progress import Steps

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
    stem = (
        f"pareto_{case.key}"
        + settings_suffix(
            case,
            {
                "measure": args.energy,
                "budget": args.budget,
                "model": _custom_model(args),
                "calibration": calibration.name,
                "limits_label": overrides_label(_limit_overrides(args)),
            },
        )
        + ("" if args.seed == 0 else f"_seed{args.seed}")
    )
    plot_front(out / f"{stem}.png", study, case, marks)
    study["marks"] = {k: list(v) for k, v in marks.items()}
    study["our_optimum"] = ours.to_json()
    study["calibration"] = calibration.to_json()
    _write_json(out / f"{stem}.json", study)
    hv = study["hypervolume"]
    print(
        f"{case.name}: {_calibration_phrase(calibration)}hypervolume on (E/E0, T/T0) up to the reference point "
        f"{tuple(study['reference_point'])}:"
    )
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
    print(f"wrote {out / f'{stem}.png'}")
    return 0


def cmd_reproduce(args) -> int:
    from capaman_sim.cases import all_cases
    from capaman_sim.evaluation import check_trajectory
    from validate.verdict import Verdict

    from .progress import Steps
    from .reproduce import reproduce

    cases = _load_cases(args.cases) if args.cases is not None else None  # an empty list is refused
    _, params, _ = _calibrated(args)
    for case in cases or []:  # refuse an infeasible case before any run
        check_trajectory(params, case.initial_trajectory())
    _check_outputs({}, _inputs(args, cases or all_cases()), folders={"--out": args.out})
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
            _verdict_status(f"{c['name']}{label}", [Verdict(v["figures"], v["tolerances"])])
            for c in data["cases"].values()
            for label, v in (("", c["validation"]), (" rest accel", c["rest_accel"]["validation"]))
        ]
        + [
            _verdict_status(
                f"{c['name']} (paper calibration)", [Verdict(c["validation"]["figures"], c["validation"]["tolerances"])]
            )
            for c in data["paper_calibration"]["cases"].values()
        ],
        default=0,
    )
    return 0 if data["all_passed"] else max(status, 1)


def cmd_calibrate(args) -> int:
    from capaman_sim.calibration_report import calibration_report, format_calibration_report
    from capaman_sim.model import RobotParameters

    _check_outputs({"--json": args.json}, _inputs(args))
    if args.calibration != "nominal":
        raise CapamanError("calibrate fits the paper calibration to the model file as it is: drop --calibration")
    report = calibration_report(RobotParameters.load(args.model), str(_model_path(args)))
    print("\n".join(format_calibration_report(report)))
    if args.json is not None:
        _write_json(args.json, report)
    return 0


def _limit_options(parser) -> None:
    """--limits, --max-accel, --max-jerk, --torque-limit (optimize.limits; degrees here, SI inside)."""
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
        type=_number,
        default=None,
        metavar="DEG/S^2",
        help="peak crank acceleration bound in deg/s^2 ('inf' relaxes it; default: the servo "
        "bound, 500 rad/s^2, with --limits model)",
    )
    parser.add_argument(
        "--max-jerk",
        type=_number,
        default=None,
        metavar="DEG/S^3",
        help="peak crank jerk bound in deg/s^3 (default none)",
    )
    parser.add_argument(
        "--torque-limit",
        type=_number,
        default=None,
        metavar="NM",
        help="|tau| bound of every crank motor in N m (default: the model's motor limits)",
    )
    parser.add_argument(
        "--servo-error",
        type=_number,
        default=None,
        metavar="NM",
        help="bound on the reference servo's predicted RMS torque error from the plan's jerk steps, "
        "N m ('inf' relaxes it; default 0.35 %% of tau_ref with --limits model)",
    )


def _limit_overrides(args) -> dict | None:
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


def _rest_option(parser, what: str = "of a case's initial trajectory") -> None:
    parser.add_argument(
        "--rest",
        choices=REST_CONDITIONS,
        default=None,
        help=f"end condition {what}: velocity (zero end rates, the paper's; the default) or accel "
        "(zero end rates and accelerations, which a servo can follow from rest)",
    )


def _version() -> str:
    from capaman_sim.versions import versions

    found = versions()
    return f"capaman {found['capaman-sim'] or 'unknown'} (mujoco {found['mujoco']}, Python {found['python']})"


def _add_video_options(parser, required: bool = False) -> None:
    # the defaults are capaman_sim.recording.rendering's, written out: importing it here would
    # import mujoco before the OpenGL backend is chosen
    parser.add_argument(
        "--video",
        type=_file_path,
        required=required,
        metavar="OUT",
        help="write a video: OUT.mp4, OUT.gif, OUT.png (one still, the end pose) or a numbered "
        "pattern such as frames/f_%%04d.png (every frame)" + ("" if required else " (default none)"),
    )
    parser.add_argument(
        "--speed",
        type=_limited(_number, "speed"),
        default=None,
        metavar="FRACTION",
        help="playback speed as a fraction of real time: 0.1 shows one simulated second in ten "
        "(default: the fastest of 1, 0.5, 0.2, 0.1, 0.05, ... that shows the motion for at least 3 s)",
    )
    parser.add_argument(
        "--fps",
        type=_limited(_number, "fps"),
        default=None,
        help="video frames per second on screen (default 30, 25 for a GIF)",
    )
    parser.add_argument(
        "--size", type=_size, default=(640, 480), metavar="WxH", help="video frame size in pixels (default 640x480)"
    )


def _model_options(parser, defaults: bool) -> None:
    """--model and --calibration, before the command (with their defaults) or after it (with
    ``defaults`` False: argparse.SUPPRESS, so that an option not repeated there keeps the value
    given before the command)."""
    parser.add_argument(
        "--model",
        type=_path,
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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="capaman", description="CaPaMan trajectory planning and MuJoCo cross-validation.")
    parser.add_argument("--version", action="version", version=_version(), help="print the version and exit")
    _model_options(parser, defaults=True)
    after = argparse.ArgumentParser(add_help=False)  # the same options after the command
    _model_options(after, defaults=False)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    def add_command(name: str, help: str):
        return sub.add_parser(name, help=help, parents=[after])

    ev = add_command("evaluate", help="torques and energies of a case's initial trajectory or a trajectory file")
    ev.add_argument("--case", help="case number 1-5, a comma-separated list, 'all', or a case file (TOML, degrees)")
    ev.add_argument("--trajectory", type=_path, help="trajectory JSON file (control_points in rad, T in s)")
    ev.add_argument(
        "--T", type=_limited(_seconds, "T"), default=None, help="duration in seconds (time-scales the trajectory)"
    )
    ev.add_argument(
        "--samples",
        type=_limited(_integer, "samples"),
        default=None,
        help=f"time samples (default {EVALUATION_SAMPLES}, or the grid a result file was computed on)",
    )
    ev.add_argument(
        "--points",
        type=_limited(_integer, "points"),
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
    ev.add_argument("--json", type=_file_path, help="write per-sample results to this JSON file")
    ev.set_defaults(run=cmd_evaluate)

    rp = add_command("replay", help="replay a trajectory in MuJoCo and compare with the analytic torques")
    rp.add_argument(
        "target", metavar="CASE_OR_TRAJECTORY", help="case number 1-5, case file (TOML) or trajectory file (JSON)"
    )
    rp.add_argument(
        "--dt",
        type=_limited(_seconds, "dt"),
        default=None,
        help="simulation timestep in seconds (default: the model's)",
    )
    rp.add_argument(
        "--T", type=_limited(_seconds, "T"), default=None, help="duration in seconds (time-scales the trajectory)"
    )
    _rest_option(rp)
    rp.add_argument("--json", type=_file_path, help="write per-step results and the summary to this JSON file")
    rp.add_argument("--log", type=_file_path, help="write an MCAP log of the feedback-alone run (Foxglove)")
    _add_video_options(rp)
    rp.set_defaults(run=cmd_replay)

    rn = add_command("render", help="render a trajectory's MuJoCo replay offscreen")
    rn.add_argument(
        "target", metavar="CASE_OR_TRAJECTORY", help="case number 1-5, case file (TOML) or trajectory file (JSON)"
    )
    rn.add_argument(
        "--T", type=_limited(_seconds, "T"), default=None, help="duration in seconds (time-scales the trajectory)"
    )
    _rest_option(rn)
    _add_video_options(rn, required=True)
    rn.set_defaults(run=cmd_render)

    pl = add_command("play", help="summarise, render or re-simulate a recorded MCAP log")
    pl.add_argument(
        "log", metavar="RUN.mcap", help="an MCAP log written by 'capaman replay --log' or 'capaman reproduce'"
    )
    _add_video_options(pl)
    pl.add_argument("--resimulate", action="store_true", help="re-run the simulation from the log and compare")
    pl.set_defaults(run=cmd_play)

    va = add_command("validate", help="replay cases in MuJoCo, check every figure, write a report")
    va.add_argument(
        "--cases",
        default=None,
        help="comma-separated case numbers or case files, or 'all' (the default unless --trajectory)",
    )
    va.add_argument(
        "--trajectory",
        type=_path,
        action="append",
        metavar="FILE",
        help="a trajectory or optimisation result JSON to validate (repeatable)",
    )
    va.add_argument("--out", type=_path, default="out/validation", help="output folder (default %(default)s)")
    va.add_argument("--no-convergence", action="store_true", help="skip the timestep convergence study")
    _rest_option(va)
    va.set_defaults(run=cmd_validate)

    op = add_command("optimize", help="optimise a case's trajectory (eq. 13) by one or all methods")
    op.add_argument("--case", required=True, help="case number 1-5, a comma-separated list, 'all', or a case file")
    op.add_argument(
        "--method",
        default="all",
        type=_method,
        metavar="{" + ",".join(METHODS + ("all",)) + "}",
        help="optimiser, or all of them (default all)",
    )
    op.add_argument(
        "--weights",
        type=_limited(_number, "weights"),
        nargs=2,
        metavar=("K1", "K2"),
        default=None,
        help="weights of E/E0 and T/T0 (default: the case's)",
    )
    op.add_argument("--seed", type=_limited(_integer, "seed"), default=0, help="random seed (default %(default)s)")
    op.add_argument(
        "--budget",
        type=_limited(_integer, "budget"),
        default=None,
        help="objective evaluations per run (default per method)",
    )
    op.add_argument(
        "--energy", choices=list(MEASURES), default=DEFAULT_MEASURE, help="energy measure E (default %(default)s)"
    )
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
        "--out", type=_path, default="out/optimize", help="folder for the result JSON files (default %(default)s)"
    )
    op.add_argument(
        "--workers",
        type=_limited(_integer, "workers"),
        default=None,
        help="local worker processes (default 1: in this process)",
    )
    op.add_argument(
        "--dask", type=_dask_address, default=None, metavar="ADDRESS", help="run the sweep on this Dask scheduler"
    )
    op.set_defaults(run=cmd_optimize)

    pa = add_command("pareto", help="the energy-time Pareto front of a case")
    pa.add_argument("--case", required=True, help="case number 1-5 or a case file")
    pa.add_argument("--seed", type=_limited(_integer, "seed"), default=0, help="random seed (default %(default)s)")
    pa.add_argument(
        "--energy", choices=list(MEASURES), default=DEFAULT_MEASURE, help="energy measure E (default %(default)s)"
    )
    pa.add_argument(
        "--budget",
        type=_limited(_integer, "budget"),
        default=None,
        metavar="EVALUATIONS",
        help="objective evaluations for each front and for the weighted optimum (default: NSGA-II "
        "100 x 100, SLSQP up to 200 iterations per duration)",
    )
    _limit_options(pa)
    pa.add_argument("--out", type=_path, default="out/pareto", help="output folder (default %(default)s)")
    pa.set_defaults(run=cmd_pareto)

    rq = add_command("reproduce", help="the main job: optimise, replay, validate, log, render, plot, report")
    rq.add_argument("--out", type=_path, default="out/reproduce", help="output folder (default %(default)s)")
    rq.add_argument("--quick", action="store_true", help="small budgets, same pipeline (about two minutes)")
    rq.add_argument(
        "--cases",
        default=None,
        help="comma-separated case numbers or case files (TOML), or 'all' (default: the paper's five)",
    )
    rq.set_defaults(run=cmd_reproduce)

    ca = add_command(
        "calibrate",
        help="fit the model's effective gravity to the paper's own numbers; unit hypotheses; case 3's directions",
    )
    ca.add_argument("--json", type=_file_path, help="write the whole fit, every table and figure, to this JSON file")
    ca.set_defaults(run=cmd_calibrate)
    return parser


def _renders(args) -> bool:
    """Whether the command draws frames (and so needs an OpenGL backend)."""
    return args.command in ("render", "reproduce") or bool(getattr(args, "video", None))


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error already printed on one line
        return exc.code
    if _renders(args):
        from capaman_sim.recording.gl import select_backend

        select_backend()  # before anything imports mujoco
    previous = _terminate_as_interrupt()
    try:
        return args.run(args)
    except Terminated:
        print("capaman: terminated (SIGTERM); what was recorded is finalised", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("capaman: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure, the libraries' own included, is one line and exit 2
        print(f"capaman: error: {error_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def printable(text: str, limit: int = 2000) -> str:
    """``text`` on one line with no control character: each one shown as its Python escape
    (a newline as \\n, ESC as \\x1b), so that nothing a file or path holds reaches the terminal raw."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
    return text if len(text) <= limit else text[:limit] + "..."


def error_line(exc: BaseException) -> str:
    """The one line that reports ``exc`` after ``capaman: error: ``, control characters escaped:
    a :class:`CapamanError` as it says; the operating system's, the libraries' and the
    interpreter's own errors named by type, with the file the system names."""
    if isinstance(exc, CapamanError):
        text = str(exc)
    elif isinstance(exc, OSError):
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        reason = exc.strerror or str(exc) or type(exc).__name__
        text = f"{where}: {reason}" if where else f"{type(exc).__name__}: {reason}"
    elif isinstance(exc, RecursionError):
        text = "an input nests too deeply to be read (RecursionError)"
    elif isinstance(exc, ArithmeticError):  # FloatingPointError, ZeroDivisionError, OverflowError
        text = f"arithmetic error, {type(exc).__name__} ({exc})"
    elif isinstance(exc, MemoryError):
        text = "out of memory"
    else:  # a library's own exception (MuJoCo, Dask, the process pool, ...)
        module = type(exc).__module__.split(".")[0]
        text = f"{'' if module == 'builtins' else module + ' '}{type(exc).__name__}: {' '.join(str(exc).split())}"
    return printable(text)


def _raise_terminated(signum, frame):
    raise Terminated()


def _terminate_as_interrupt():
    """Make SIGTERM raise :class:`~capaman_sim.fileio.Terminated` (a KeyboardInterrupt) in the main
    thread while a command runs, so that it stops like Ctrl-C and finalises what it recorded.
    Returns the previous handler (None where no handler can be set: not the main thread)."""
    try:
        return signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # signal only works in the main thread
        return None

"""``capaman replay`` and ``capaman render``: a target's MuJoCo replay, judged against the analytic
torques, or drawn."""

from __future__ import annotations

import argparse
from typing import Any, cast

from ..display import calibration_phrase, case_keys, mujoco_integrator, render_video, replay_progress, video_label
from ..outputs import write_json
from ..session import Session, Target
from ..status import verdict_status


def cmd_replay(args: argparse.Namespace) -> int:
    from capaman_sim.limits import check_steps
    from capaman_sim.simulation.dynamic import SimulationDiverged
    from capaman_sim.simulation.plan import simulation_times
    from capaman_sim.simulation.replay import replay_trajectory
    from capaman_sim.simulation.settings import ReplaySettings
    from validate.documents import partial_document, replay_document
    from validate.verdict import check_outlasts_window, judge

    session = Session.start(args)
    target = session.target(args.target, duration=args.T, rest=args.rest)
    model, case = session.model, target.case
    settings = ReplaySettings(timestep=args.dt)
    resolved = settings.resolved(model)
    timestep = cast(float, resolved.timestep)  # resolved: filled in from the model
    duration = float(target.trajectory.duration)
    check_steps(duration, timestep, resolved.settle, "the replay")
    check_outlasts_window(model, session.params, target.trajectory, settings)  # before anything is simulated
    session.check_outputs(
        {"--json": args.json, "--log": args.log, "--video": args.video},
        [case],
        {"the trajectory file": target.file},
    )
    recorder = _log_recorder(session, target, settings) if args.log else None
    steps = len(simulation_times(duration, timestep))
    bar, progress = replay_progress(f"replay {target.title.split(':')[0]}", steps, 3)
    try:
        replays = replay_trajectory(
            model, session.params, target.trajectory, settings, progress=progress, recorder=recorder
        )
    except SimulationDiverged as exc:
        if args.json is not None:
            write_json(args.json, partial_document(exc.replay, str(exc)))
        raise
    finally:
        bar.close()
    verdict = judge(replays, session.model_path)
    _print_verdict(session, target, replays, verdict)
    if args.json is not None:
        output = replay_document(replays, verdict)
        output["case"] = case.number if case is not None else None
        output["calibration"] = session.calibration.to_json()
        output.update(case_keys(case))
        write_json(args.json, output)
    if args.log:
        print(f"wrote {args.log} ({len(replays.plan.t)} steps)")
    if args.video:
        label = video_label(case.name if case else "", target.document.get("method"))
        render_video(model, replays.feedback.t, replays.feedback.qpos, args, label)
    return verdict_status(target.title.split(";")[0], [verdict])


def _log_recorder(session: Session, target: Target, settings: Any) -> Any:
    """The recorder of the MCAP log --log names, with the model's portable MJCF attached."""
    from capaman_sim.recording.logs import replay_log
    from capaman_sim.recording.portable_model import portable_mjcf

    # compiles to the very model that runs
    model_xml, assets = portable_mjcf(session.model_path, session.calibration, reference=session.model)
    log = replay_log(
        session.args.log,
        session.model,
        model_xml,
        target.trajectory,
        settings,
        target.case.key if target.case is not None else None,
        target.document.get("method", "initial"),
        session.args.target,
        assets,
        session.calibration,
    )
    return log.recording


def _print_verdict(session: Session, target: Target, replays: Any, verdict: Any) -> None:
    from validate.presentation import format_verdict

    dt = replays.settings.timestep
    print(
        format_verdict(
            f"{target.title}; {calibration_phrase(session.calibration)}"
            f"replay at dt = {1e3 * dt:g} ms ({mujoco_integrator(session.model)}), "
            f"{len(replays.plan.t)} steps, start window {1e3 * verdict.metrics['start_window']:.1f} ms "
            "left out of the feedback-alone torque and tracking figures",
            verdict,
        )
    )


def cmd_render(args: argparse.Namespace) -> int:
    from capaman_sim.simulation.dynamic import dynamic_replay

    session = Session.start(args)
    target = session.target(args.target, duration=args.T, rest=args.rest)
    session.check_outputs({"--video": args.video}, [target.case], {"the trajectory file": target.file})
    run = dynamic_replay(session.model, session.params, target.trajectory, "feedback")
    label = video_label(target.case.name if target.case else "", target.document.get("method"))
    render_video(session.model, run.t, run.qpos, args, label)
    return 0

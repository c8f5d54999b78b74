"""What the commands show besides their tables: the calibration phrase of a title, the case keys
of a document, the progress of a replay, and the video of a run with its label."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from capaman_sim.calibration import Calibration
    from capaman_sim.cases import Case

    from .progress import Steps


def calibration_phrase(calibration: Calibration) -> str:
    """'calibration paper (g = ...), ' for a calibrated model; '' for the nominal one."""
    return "" if calibration.name == "nominal" else f"calibration {calibration.describe()}, "


def case_keys(case: Case | None) -> dict:
    """What a document says of its case: ``case_key`` and the full ``case_definition``."""
    return {} if case is None else {"case_key": case.key, "case_definition": case.to_dict()}


def mujoco_integrator(model: Any) -> str:
    """The name of ``model``'s integrator: 'RK4', 'IMPLICITFAST', ..."""
    import mujoco

    return mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")


def replay_progress(label: str, steps: int, runs: int) -> tuple[Steps, Callable[[str, float], None]]:
    """A :class:`capaman.progress.Steps` over every simulation step of ``runs`` runs, fed as the
    ``progress(mode, fraction)`` of :func:`~capaman_sim.simulation.replay.replay_trajectory`."""
    from .progress import Steps

    bar = Steps(label, steps * runs, "steps")
    return bar, lambda mode, fraction: bar(round(fraction * steps * runs), text=mode)


def video_label(case: str, method: str | None) -> str:
    """The overlay's label: 'case 1, slsqp optimum' or 'case 1, initial trajectory'."""
    what = "initial trajectory" if method in (None, "", "initial") else f"{method} optimum"
    return f"{case}, {what}" if case else what


def render_video(model: Any, t, qpos, args: argparse.Namespace, label: str) -> None:
    """Render ``qpos`` (n, nq) at times ``t`` (n,) s to ``args.video`` with the video options, and
    say what was written."""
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

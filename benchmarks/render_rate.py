"""Offscreen rendering speed: frames per second at 640 x 480 (MUJOCO_GL, default egl), with the
project's visual settings, with the overlay added, and with MuJoCo's defaults for comparison; how
much of the frame the robot fills with the video camera (segmentation rendering); and what one
video costs (``render_states``, as the main job calls it, on the feedback-alone replay of case 3's
initial trajectory: 121 frames), in CPU seconds of this process and of ffmpeg, at 640 x 480 and at
the quick run's 320 x 240.

    python3 benchmarks/render_rate.py [--frames 60] [--no-video]

Prints the figures; asserts nothing.
"""

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

from capaman_sim.recording.gl import select_backend

select_backend()  # MUJOCO_GL, before mujoco is imported

import mujoco  # noqa: E402

from capaman_sim.model import default_model_path, load_model  # noqa: E402
from capaman_sim.recording.framing import framed_camera  # noqa: E402
from capaman_sim.recording.rendering import DEFAULT_SIZE, FrameRenderer, frame_fill, overlay  # noqa: E402
from capaman_sim.simulation.assembly import home_qpos  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--no-video", action="store_true", help="skip the whole-video figures")
    args = parser.parse_args()
    model = load_model()
    qpos = home_qpos(model)
    trace = [[0.0, 0.0, 0.13], [0.0, 0.01, 0.135], [0.01, 0.02, 0.14]]
    renderer = FrameRenderer(model, camera=framed_camera(model, qpos, DEFAULT_SIZE))
    renderer.render(qpos, trace)
    start = time.perf_counter()
    for _ in range(args.frames):
        renderer.render(qpos, trace)
    tuned = args.frames / (time.perf_counter() - start)
    start = time.perf_counter()
    for _ in range(args.frames):
        overlay(renderer.render(qpos, trace), "case 1, slsqp optimum", "", "t = 0.170 s / 0.336 s", "x0.1")
    with_overlay = args.frames / (time.perf_counter() - start)
    fill = frame_fill(renderer, qpos)
    renderer.close()

    plain = mujoco.MjModel.from_xml_path(str(default_model_path()))
    plain.vis.quality.shadowsize, plain.vis.quality.offsamples = 4096, 4  # MuJoCo's defaults
    data = mujoco.MjData(plain)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(plain, data)
    with mujoco.Renderer(plain, 480, 640) as default:
        default.update_scene(data)
        default.render()
        start = time.perf_counter()
        for _ in range(args.frames // 4 or 1):
            default.update_scene(data)
            default.render()
        slow = (args.frames // 4 or 1) / (time.perf_counter() - start)
    print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}, 640 x 480")
    print(f"  project settings (512 px shadows, no reflection, no multisampling): {tuned:6.1f} frames/s")
    print(f"  the same with the video overlay (Pillow)                          : {with_overlay:6.1f} frames/s")
    print(f"  MuJoCo defaults (4096 px shadows, 4x multisampling, reflections)  : {slow:6.1f} frames/s")
    print(
        f"  robot in the frame at the home pose: bounding box {fill['width']:.2f} x {fill['height']:.2f} "
        f"of the frame, {100 * fill['pixels']:.0f} % of the pixels"
    )
    if not args.no_video:
        for size in ((640, 480), (320, 240)):
            print(video_cost(model, size))
    print(f"load average (1, 5, 15 min): {' / '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process (its threads: the GL rasteriser's too) and of
    its finished children (ffmpeg)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


def video_cost(model, size) -> str:
    """One MP4 of case 3's initial trajectory (0.3 s, replayed feedback-alone) at ``size``."""
    from capaman_sim.cases import load_case
    from capaman_sim.model import RobotParameters
    from capaman_sim.recording.rendering import render_states
    from capaman_sim.simulation.replay import dynamic_replay

    run = dynamic_replay(model, RobotParameters.from_model(model), load_case("3").initial_trajectory(), "feedback")
    with tempfile.TemporaryDirectory() as folder:
        (own, children), start = _cpu(), time.perf_counter()
        info = render_states(model, run.t, run.qpos, Path(folder) / "case3.mp4", size=size, label="case 3, initial")
        wall, (own_after, children_after) = time.perf_counter() - start, _cpu()
    return (
        f"  one video, {size[0]} x {size[1]}, {info['frames']} frames: {wall:5.2f} s wall, CPU "
        f"{own_after - own:5.2f} s here + {children_after - children:4.2f} s ffmpeg"
    )


if __name__ == "__main__":
    main()

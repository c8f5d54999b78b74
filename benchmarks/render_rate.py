"""Offscreen rendering speed: frames per second at 640 x 480 (MUJOCO_GL, default egl), with the
project's visual settings, with the overlay added, and with MuJoCo's defaults for comparison; and
how much of the frame the robot fills with the video camera (segmentation rendering).

    python3 benchmarks/render_rate.py [--frames 60]

Prints the figures; asserts nothing.
"""

import argparse
import os
import time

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


if __name__ == "__main__":
    main()

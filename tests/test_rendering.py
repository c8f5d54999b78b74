"""Videos that show the motion: slowed to last at least 3 s on screen, the first and last pose
held, an overlay, a camera the robot fills with all three legs in view, GIF delays in
milliseconds, a PNG still where it was asked for. Renders are small (rendering runs at about 15
frames/s at 640 x 480 on a loaded 2-core machine)."""

import re

import numpy as np
import pytest
from PIL import Image

from capaman.cli import main
from capaman_sim.recording.framing import framed_camera, robot_geoms
from capaman_sim.recording.rendering import (
    FrameRenderer,
    default_speed,
    frame_fill,
    frame_indices,
    overlay,
    render_states,
)

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
SMALL = "160x120"


@pytest.fixture(scope="module")
def motion(model, params, cases):
    """Recorded states of the feedback-alone run of case 3 at T = 0.2 s."""
    from capaman_sim.simulation.dynamic import dynamic_replay

    run = dynamic_replay(model, params, cases[2].initial_trajectory().with_duration(0.2), "feedback")
    return run.t, run.qpos


@pytest.mark.parametrize("duration", np.geomspace(1e-3, 30.0, 41))
def test_the_default_speed_shows_any_motion_for_three_seconds_and_is_a_round_number(duration):
    speed = default_speed(duration)
    assert duration / speed >= 3.0 - 1e-9
    assert speed == 1.0 or duration / speed < 3.0 * 2.5 + 1e-9  # never slower than the next 1-2-5 step needs
    mantissa = speed / 10.0 ** np.floor(np.log10(speed) + 1e-12)
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9 and speed <= 1.0


def test_frames_are_the_nearest_states_and_end_on_the_last():
    t = np.arange(11) * 0.01  # 0 .. 0.1 s
    np.testing.assert_array_equal(frame_indices(t, 30.0), [0, 3, 7, 10])  # 0, 1/30, 2/30, 3/30 s: 0.1 s is the last
    np.testing.assert_array_equal(frame_indices(t, 25.0), [0, 4, 8, 10])  # 0, 0.04, 0.08 and the end


def test_replay_video_lasts_three_seconds_holds_both_ends_and_shows_the_overlay(tmp_path, capsys):
    """`capaman replay 1 --video x.mp4`: the 0.3 s motion at x0.1 (3 s) between two 0.5 s holds;
    the overlay's 'start (held)' tag is the only difference between the last held frame and the
    first moving one (the same state)."""
    import imageio.v3 as iio

    video = tmp_path / "x.mp4"
    assert main(["replay", "1", "--video", str(video), "--size", SMALL]) == 0
    out = capsys.readouterr().out
    motion_frames = int(np.floor(0.3 / 0.1 * 30 + 1e-9)) + 1  # 91: one per 1/300 simulated s
    assert f"wrote {video} ({motion_frames + 30} frames, 4.0 s on screen at 30 frames/s, speed x0.1" in out
    frames = np.stack(list(iio.imiter(video))).astype(int)
    assert frames.shape == (motion_frames + 30, 120, 160, 3)
    assert (len(frames) - 30) / 30 >= 3.0  # the motion alone lasts 3 s on screen
    held = np.abs(np.diff(frames[:15], axis=0)).mean(), np.abs(np.diff(frames[-15:], axis=0)).mean()
    assert max(held) < 1.0  # the first and the last pose stand still for half a second
    tag = np.abs(frames[14] - frames[15]).mean(axis=2)  # 'start (held)' disappears top right
    top_right = tag[:25, 80:]
    assert top_right.mean() > 10 * (tag.sum() - top_right.sum()) / (tag.size - top_right.size) and top_right.max() > 100
    assert np.abs(frames[15] - frames[-16]).mean() > 1.0  # and in between the robot moves


def test_overlay_writes_light_text_on_dark_boxes_in_the_corners_only():
    frame = np.full((240, 320, 3), 128, dtype=np.uint8)
    drawn = overlay(frame, "case 1, slsqp optimum", "start (held)", "t = 0.000 s / 0.300 s", "x0.1 (10x slow motion)")
    changed = np.any(drawn != frame, axis=2)
    assert (
        changed[:30, :160].any()
        and changed[:30, 220:].any()
        and changed[-30:, :160].any()
        and changed[-30:, 200:].any()
    )
    assert not changed[60:180, :].any()  # the middle, where the robot is, is left alone
    assert drawn.max() > 240 and drawn[changed].min() < 80  # white text on translucent dark boxes


def test_gif_frames_have_their_durations_in_milliseconds(model, motion, tmp_path):
    t, qpos = motion
    info = render_states(model, t, qpos, tmp_path / "x.gif", size=(96, 72), speed=0.5, label="case 3")
    gif = Image.open(tmp_path / "x.gif")
    durations = []
    for k in range(gif.n_frames):
        gif.seek(k)
        durations.append(gif.info["duration"])
    moving = len(frame_indices(t, 25.0 / 0.5))
    assert durations == [500] + [40] * moving + [500]  # 25 frames/s, both holds one 500 ms frame
    assert info["frames"] == gif.n_frames and info["seconds"] == pytest.approx(1.0 + 0.04 * moving)


def test_a_png_still_goes_to_the_file_asked_for_and_a_pattern_to_numbered_files(tmp_path, capsys):
    still = tmp_path / "still.png"
    assert main(["render", "3", "--T", "0.2", "--video", str(still), "--size", SMALL]) == 0
    assert f"wrote {still} (a still" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["still.png"] and Image.open(still).size == (160, 120)
    pattern = tmp_path / "frames" / "f_%03d.png"
    assert main(["render", "3", "--T", "0.2", "--video", str(pattern), "--size", SMALL, "--speed", "0.5"]) == 0
    names = sorted(p.name for p in (tmp_path / "frames").iterdir())
    count = int(np.floor(0.2 * 30 / 0.5 + 1e-9)) + 1
    assert names == [f"f_{k:03d}.png" for k in range(count)]
    out = capsys.readouterr().out
    assert re.search(rf"wrote \S+f_000\.png \.\. \S+f_{count - 1:03d}\.png \({count} PNG frames", out), out


def test_the_camera_frames_the_robot_with_all_three_legs_in_view(model, motion):
    t, qpos = motion
    shown = qpos[frame_indices(t, 300.0)]
    renderer = FrameRenderer(model, (320, 240), framed_camera(model, shown, (320, 240)))
    try:
        fills = [frame_fill(renderer, q) for q in shown[::10]]
        ids = renderer.segmentation(shown[len(shown) // 2])
    finally:
        renderer.close()
    assert min(max(f["width"], f["height"]) for f in fills) > 0.8  # 0.81-0.85 measured: the robot fills it
    assert min(min(f["width"], f["height"]) for f in fills) > 0.6
    assert all(f["width"] < 0.99 and f["height"] < 0.99 for f in fills)  # and is never cut by the edge
    import mujoco

    for leg in (1, 2, 3):
        for part in ("crank", "coupler", "follower"):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{part}_{leg}")
            assert np.sum(ids == g) > 30, f"{part}_{leg} hidden"
    assert set(robot_geoms(model)) >= {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "platform")}


def test_the_trace_passes_within_its_tolerance_of_every_frames_centre_with_few_capsules():
    from capaman_sim.recording.rendering import trace_polylines

    turn = np.linspace(0.0, 2.0, 150)  # a smooth path of 150 centres, 1 cm across, as a platform's
    points = 0.01 * np.column_stack([np.cos(turn), np.sin(turn), 0.3 * turn**2])
    tolerance = 7e-6  # 0.01 of a pixel at 640 x 480, where a pixel spans about 0.7 mm at the platform
    polylines = trace_polylines(points, tolerance)
    assert len(polylines) == len(points)
    for k, line in enumerate(polylines):
        assert line[0] == 0 and line[-1] == k and line == sorted(set(line))
        drawn = points[line]
        for p in points[: k + 1]:  # every centre up to frame k lies near a drawn segment
            a, b = (drawn[:-1], drawn[1:]) if len(drawn) > 1 else (drawn, drawn)
            ab = b - a
            s = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0, 1)
            assert np.min(np.linalg.norm(p - (a + s[:, None] * ab), axis=1)) <= tolerance * (1 + 1e-9)
    assert len(polylines[-1]) < len(points) / 4  # and it takes far fewer capsules than frames


def test_the_overlay_composites_the_boxes_as_a_whole_frame_composite_would():
    """The reference: every box drawn on one frame-sized layer composited over the whole frame,
    also where the boxes overlap (a small frame)."""
    from PIL import Image, ImageDraw, ImageFont

    rng = np.random.default_rng(1)
    texts = ("case 1, slsqp optimum", "start (held)", "t = 0.000 s / 0.300 s", "x0.1 (10x slow motion)")
    for width, height in ((320, 240), (64, 48), (20, 12)):
        frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        image = Image.fromarray(frame).convert("RGBA")
        layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
        draw = ImageDraw.Draw(layer)
        font, pad = ImageFont.load_default(size=max(10, round(0.042 * height))), max(3, round(0.012 * height))
        for text, corner in zip(texts, ("tl", "tr", "bl", "br"), strict=True):
            x0, y0, x1, y1 = draw.multiline_textbbox((0, 0), text, font=font)
            x = pad if corner[1] == "l" else width - (x1 - x0) - 3 * pad
            y = pad if corner[0] == "t" else height - (y1 - y0) - 3 * pad
            box = [x, y, x + (x1 - x0) + 2 * pad, y + (y1 - y0) + 2 * pad]
            draw.rounded_rectangle(box, radius=pad, fill=(0, 0, 0, 140))
            draw.multiline_text((x + pad - x0, y + pad - y0), text, font=font, fill=(255, 255, 255, 255))
        reference = np.asarray(Image.alpha_composite(image, layer).convert("RGB"))
        np.testing.assert_array_equal(overlay(frame, *texts), reference)


def test_the_camera_is_framed_on_the_hull_of_the_robot_as_on_all_its_points(model, motion):
    from capaman_sim.recording.framing import _camera_axes, hull_vertices, projected_extent, robot_points

    t, qpos = motion
    points = robot_points(model, qpos[:: max(1, len(qpos) // 30)])
    hull = hull_vertices(points)
    assert 10 < len(hull) < len(points) / 20
    camera = framed_camera(model, qpos, (320, 240))
    fovy, forward = float(model.vis.global_.fovy), _camera_axes(camera.azimuth, camera.elevation)[0]
    for distance in (camera.distance, 2 * camera.distance, 0.7 * camera.distance):
        lookat = camera.lookat + 0.01 * forward
        view = (lookat, distance, camera.azimuth, camera.elevation, fovy, 4 / 3)
        for whole, of_hull in zip(projected_extent(points, *view), projected_extent(hull, *view), strict=True):
            np.testing.assert_array_equal(whole, of_hull)

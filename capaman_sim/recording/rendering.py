"""Offscreen rendering of recorded states to a video: MP4, GIF or PNG stills (:mod:`.video_files`).

Works headless on a CPU machine through MuJoCo's EGL backend (Mesa llvmpipe) or OSMesa: set
``MUJOCO_GL`` before importing mujoco, or call :func:`capaman_sim.recording.gl.select_backend`
first, as ``capaman`` does. The visual settings are tuned for speed (benchmark:
``benchmarks/render_rate.py``): shadows with a 512 px map, no reflections, no multisampling.

What a video shows:

* the motion at ``speed``, a fraction of real time (0.1: ten times slower than real time, one
  simulated second lasts ten seconds on screen). The default is the largest 1, 2 or 5 x 10^k
  up to 1 that makes the motion last at least :data:`MIN_SCREEN_SECONDS` on screen (0.1 for a
  0.3 s motion, 0.05 for 0.25 s, 1 for 3 s and more);
* the first and the last pose held :data:`HOLD_SECONDS` each;
* an overlay: the label (case and method) top left, the simulated time bottom left, the speed
  bottom right, "start"/"end" top right during the holds;
* a camera framed on every geom but the floor over the whole motion, from leg 1's side (all
  three legs and cranks in view), at the distance that makes the larger projected extent span
  :data:`~capaman_sim.recording.framing.FILL` of the frame (:mod:`.framing`);
* the platform centre's path up to the current frame drawn as a trace: capsules through some of
  the frames' centres, passing within :data:`TRACE_TOLERANCE` pixel of every one.

MP4 frames follow at ``fps`` (default 30); GIF frames at 25 frames/s by default (GIF delays come
in 10 ms units, so 40 ms is exact), each hold being one frame shown for 500 ms. A ``.png`` path
writes one still, the end pose with the whole trace, to exactly that file; a name with a printf
pattern (``frame_%04d.png``) writes every frame of the motion, numbered from 0.
"""

from __future__ import annotations

import copy
import functools
import math
import re
import warnings
from pathlib import Path

import mujoco
import numpy as np

from ..errors import CapamanError
from ..limits import check_limit
from .framing import framed_camera, robot_geoms
from .gl import gl_errors
from .video_files import write_gif, write_mp4, write_pngs

DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30.0  # MP4 and PNG sequences
GIF_FPS = 25.0  # GIF delays are multiples of 10 ms: 40 ms per frame is exact
MIN_SCREEN_SECONDS = 3.0  # the default speed makes the motion last at least this long on screen
HOLD_SECONDS = 0.5  # first and last pose held this long
TRACE_RGBA = np.array([1.0, 0.75, 0.1, 1.0], dtype=np.float32)
TRACE_RADIUS = 0.0015  # m
TRACE_TOLERANCE = 0.01  # pixel: how far the drawn trace may pass from a frame's platform centre
SUFFIXES = (".mp4", ".gif", ".png")


class RenderingUnavailable(CapamanError):
    """No OpenGL context could be created for offscreen rendering."""


def default_speed(duration: float) -> float:
    """The largest speed of 1, 2 or 5 x 10^k, at most 1 (real time), that shows a ``duration``
    (s) motion for at least :data:`MIN_SCREEN_SECONDS` on screen."""
    most = float(duration) / MIN_SCREEN_SECONDS
    if not most > 0:
        return 1.0
    if most >= 1.0:
        return 1.0
    exponent = int(math.floor(math.log10(most) + 1e-12))
    return max(m * 10.0**exponent for m in (1.0, 2.0, 5.0) if m * 10.0**exponent <= most * (1 + 1e-12))


def speed_label(speed: float) -> str:
    """'x0.1 (10x slow motion)', 'x1 (real time)', 'x2 (2x fast)'."""
    if abs(speed - 1.0) < 1e-12:
        return "x1 (real time)"
    return f"x{speed:g} ({1 / speed:.3g}x slow motion)" if speed < 1 else f"x{speed:g} ({speed:g}x fast)"


def frame_indices(times, rate: float) -> np.ndarray:
    """Indices into ``times`` (s, increasing) of the states shown at ``rate`` frames per simulated
    second: one per 1/rate from the first time on, the nearest recorded state, and the last state
    always (the motion ends where it ends)."""
    times = np.asarray(times, dtype=float)
    if len(times) == 0:
        return np.zeros(0, dtype=int)
    count = check_limit(
        "frames",
        int(math.floor((times[-1] - times[0]) * rate + 1e-9)) + 1,
        f"a video of {times[-1] - times[0]:.4g} s at {rate:g} frames per simulated second: its frame count",
    )
    wanted = times[0] + np.arange(count) / rate
    after = np.clip(np.searchsorted(times, wanted), 0, len(times) - 1)
    before = np.clip(after - 1, 0, len(times) - 1)
    nearest = np.where(np.abs(times[before] - wanted) <= np.abs(times[after] - wanted), before, after)
    if nearest[-1] != len(times) - 1:
        nearest = np.append(nearest, len(times) - 1)
    return nearest


@functools.lru_cache(maxsize=8)
def _font(pixels: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=pixels)  # Pillow's bundled scalable font


def overlay(
    frame: np.ndarray, top_left: str = "", top_right: str = "", bottom_left: str = "", bottom_right: str = ""
) -> np.ndarray:
    """``frame`` (h, w, 3) uint8 with white text on translucent dark boxes in its corners; the
    font (Pillow's bundled scalable one) is 4.2 % of the frame height. Only the boxes are
    composited (boxes that overlap, in a small frame, together): the rest of the frame is copied."""
    from PIL import Image, ImageDraw

    height, width = frame.shape[:2]
    font = _font(max(10, round(0.042 * height)))
    pad = max(3, round(0.012 * height))
    boxes = []  # (box corners, text origin, text), in drawing order
    for text, (vertical, horizontal) in (
        (top_left, "tl"),
        (top_right, "tr"),
        (bottom_left, "bl"),
        (bottom_right, "br"),
    ):
        if text:
            x0, y0, x1, y1 = _text_box(text, font)
            x = pad if horizontal == "l" else width - (x1 - x0) - 3 * pad
            y = pad if vertical == "t" else height - (y1 - y0) - 3 * pad
            boxes.append(((x, y, x + (x1 - x0) + 2 * pad, y + (y1 - y0) + 2 * pad), (x + pad - x0, y + pad - y0), text))
    out = np.array(frame, dtype=np.uint8, copy=True)
    for group in _overlapping(boxes, width, height):
        left, top = min(b[0][0] for b in group) - 2, min(b[0][1] for b in group) - 2  # 2 px of margin
        right, bottom = max(b[0][2] for b in group) + 3, max(b[0][3] for b in group) + 3
        left, top, right, bottom = max(left, 0), max(top, 0), min(right, width), min(bottom, height)
        if left >= right or top >= bottom:
            continue
        layer = Image.new("RGBA", (right - left, bottom - top), (0, 0, 0, 0))
        draw = ImageDraw.Draw(layer)
        for (bx0, by0, bx1, by1), (tx, ty), text in group:
            draw.rounded_rectangle([bx0 - left, by0 - top, bx1 - left, by1 - top], radius=pad, fill=(0, 0, 0, 140))
            draw.multiline_text((tx - left, ty - top), text, font=font, fill=(255, 255, 255, 255))
        under = Image.fromarray(out[top:bottom, left:right]).convert("RGBA")
        out[top:bottom, left:right] = np.asarray(Image.alpha_composite(under, layer).convert("RGB"))
    return out


@functools.lru_cache(maxsize=64)
def _text_box(text: str, font) -> tuple[int, int, int, int]:
    """Pillow's bounding box of ``text`` drawn at the origin in ``font``."""
    from PIL import Image, ImageDraw

    x0, y0, x1, y1 = ImageDraw.Draw(Image.new("RGBA", (1, 1))).multiline_textbbox((0, 0), text, font=font)
    return int(x0), int(y0), int(x1), int(y1)


def _overlapping(boxes: list, width: int, height: int) -> list[list]:
    """``boxes`` in groups whose rectangles (with a pixel of margin) overlap, each in drawing order."""
    groups: list[list] = []
    for box in boxes:
        x0, y0, x1, y1 = box[0]
        touching = [
            g
            for g in groups
            if any(x0 <= b[2] + 1 and b[0] <= x1 + 1 and y0 <= b[3] + 1 and b[1] <= y1 + 1 for b, _, _ in g)
        ]
        merged = [b for g in touching for b in g] + [box]
        groups = [g for g in groups if g not in touching] + [sorted(merged, key=boxes.index)]
    return groups


class FrameRenderer:
    """Renders qpos states of ``model`` to RGB arrays (height, width, 3), uint8. Works on a copy
    of ``model`` (offscreen buffer size, shadow map and multisampling are set on it)."""

    def __init__(self, model: mujoco.MjModel, size=DEFAULT_SIZE, camera: mujoco.MjvCamera | None = None):
        width, height = (int(s) for s in size)
        if width <= 0 or height <= 0:
            raise CapamanError(f"image size must be positive, got {width} x {height}")
        # the renderer's own copy: the caller's model keeps its visual settings
        self.model = model = copy.deepcopy(model)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.quality.offsamples = 0
        model.vis.quality.shadowsize = 512
        try:
            self.renderer = mujoco.Renderer(model, height, width)
        except gl_errors() as exc:  # EGL and OSMesa failures surface as several exception types
            raise RenderingUnavailable(
                f"offscreen rendering is unavailable: {' '.join(str(exc).split())} (set "
                "MUJOCO_GL=egl or osmesa before mujoco is imported, or call "
                "capaman_sim.recording.gl.select_backend() first)"
            ) from None
        self.data = mujoco.MjData(model)
        self.camera = camera or framed_camera(model, model.qpos0, (width, height))
        self.platform = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")

    def _scene(self, qpos, trace=None):
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera)
        scene = self.renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        if trace is not None and len(trace) > 1:
            for a, b in zip(trace[:-1], trace[1:], strict=True):
                if scene.ngeom >= scene.maxgeom:
                    break
                geom = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(
                    geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), TRACE_RGBA
                )
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, TRACE_RADIUS, a, b)
                scene.ngeom += 1

    def render(self, qpos, trace=None) -> np.ndarray:
        """One frame of state ``qpos``; ``trace`` (n, 3) world points drawn as a polyline."""
        self._scene(qpos, trace)
        return self.renderer.render()  # a new array each call

    def segmentation(self, qpos) -> np.ndarray:
        """(height, width) geom id seen at each pixel of state ``qpos`` (-1: none)."""
        self._scene(qpos)
        self.renderer.enable_segmentation_rendering()
        try:
            ids = self.renderer.render()
        finally:
            self.renderer.disable_segmentation_rendering()
        return np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1)

    def platform_centre(self, qpos) -> np.ndarray:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xpos[self.platform].copy()

    def close(self):
        self.renderer.close()


def frame_fill(renderer: FrameRenderer, qpos) -> dict:
    """How much of the frame the robot fills at state ``qpos``, from segmentation rendering: the
    width and height of the bounding box of robot-geom pixels (fractions of the frame) and the
    fraction of pixels that show the robot."""
    ids = renderer.segmentation(qpos)
    mask = np.isin(ids, robot_geoms(renderer.model))
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return {"width": 0.0, "height": 0.0, "pixels": 0.0}
    return {
        "width": (cols.max() - cols.min() + 1) / mask.shape[1],
        "height": (rows.max() - rows.min() + 1) / mask.shape[0],
        "pixels": float(mask.mean()),
    }


_CONVERSION = re.compile(r"%(?:%|0?([0-9]{0,3})d|.?)")  # a printf field of a file name, or %%
MAX_FRAME_DIGITS = 12  # the widest frame number of a numbered PNG pattern (f_%012d.png)


def video_format(path, what: str = "video file") -> tuple[str, bool]:
    """The format a video path names: (its suffix, one of :data:`SUFFIXES`; whether it is a
    numbered PNG pattern such as ``frame_%04d.png``, one file per frame). Raises
    :class:`CapamanError`, naming the path ``what``, for printf fields in its name other than one
    integer of at most :data:`MAX_FRAME_DIGITS` digits (``f_%2000000000d.png`` would build a 2 GB
    name: refused before any name is built) and for another suffix."""
    name = Path(path).name
    fields = [m for m in _CONVERSION.finditer(name) if m.group(0) != "%%"]
    if fields and (
        len(fields) > 1 or fields[0].group(0)[-1:] != "d" or int(fields[0].group(1) or 0) > MAX_FRAME_DIGITS
    ):
        raise CapamanError(
            f"{what} {name!r}: a numbered PNG pattern takes one integer field of at most "
            f"{MAX_FRAME_DIGITS} digits, such as frame_%04d.png"
        )
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise CapamanError(f"{what} must end in .mp4, .gif or .png, got '{name}'")
    return suffix, suffix == ".png" and bool(fields)


def _fork_warning_ignored(function):
    """``function`` with the warning a process that loaded JAX gives at every ``os.fork`` ignored:
    the fork that starts ffmpeg execs at once, which is what the warning asks for."""

    @functools.wraps(function)
    def quiet(*args, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            return function(*args, **kwargs)

    return quiet


def trace_polylines(points, tolerance: float) -> list[list[int]]:
    """For each k, the indices of a polyline from ``points[0]`` to ``points[k]`` ((n, 3), m) through
    some of the points in between, that passes within ``tolerance`` (m) of every point it skips:
    a trace drawn as a few capsules instead of one per frame. Greedy: a point is kept when the
    chord from the last kept point to the next one would leave a skipped point farther away."""
    points = np.asarray(points, dtype=float)
    kept, polylines = [0], []
    for k in range(len(points)):
        if k - kept[-1] >= 2 and _farthest_from_chord(points[kept[-1] : k + 1]) > tolerance:
            kept.append(k - 1)
        polylines.append(kept + [k] if k > kept[-1] else list(kept))
    return polylines


def _farthest_from_chord(points: np.ndarray) -> float:
    """The largest distance (m) of ``points`` from the segment joining the first and the last."""
    a, ab = points[0], points[-1] - points[0]
    length = float(ab @ ab)
    s = np.clip((points - a) @ ab / length, 0.0, 1.0) if length > 0 else np.zeros(len(points))
    return float(np.max(np.linalg.norm(points - (a + s[:, None] * ab), axis=1)))


class _Shots:
    """The images of one video's frames: each state rendered once with the platform centre's
    trace up to it (:func:`trace_polylines`, within :data:`TRACE_TOLERANCE` pixel of the path
    through every frame's centre), and its overlay for each phase it is shown in."""

    TAGS = {"start": "start (held)", "end": "end (held)", "still": "end pose, path traced"}

    def __init__(self, renderer: FrameRenderer, times, qpos, motion, trace: bool, label: str, speed: float):
        self.renderer, self.times, self.qpos, self.motion = renderer, times, qpos, motion
        self.label, self.speed, self.duration = label, speed, float(times[-1] - times[0])
        self.centres = np.array([renderer.platform_centre(qpos[i]) for i in motion]) if trace else None
        camera, height = renderer.camera, renderer.renderer.height
        pixel = 2.0 * camera.distance * math.tan(math.radians(renderer.model.vis.global_.fovy) / 2) / height
        self.polylines = trace_polylines(self.centres, TRACE_TOLERANCE * pixel) if trace else None
        self._rendered: dict[int, np.ndarray] = {}  # the state rendered last, without its overlay
        self._shown: dict[tuple[int, str], np.ndarray] = {}  # the frame shown last

    def image(self, i: int, phase: str) -> np.ndarray:
        """The frame of state ``i`` in ``phase`` (``start``, ``motion``, ``end``, ``still``); a held
        frame is rendered once, and so is a state shown in two phases (a hold and the motion)."""
        if (i, phase) not in self._shown:
            if i not in self._rendered:
                trace = None
                if self.polylines is not None and self.centres is not None:
                    last = int(np.searchsorted(self.motion, i, side="right")) - 1  # the frames up to state i
                    trace = self.centres[self.polylines[last]]
                self._rendered = {i: self.renderer.render(self.qpos[i], trace)}
            clock = f"t = {self.times[i] - self.times[0]:.3f} s / {self.duration:.3f} s"
            shown = "" if phase == "still" else speed_label(self.speed)
            image = overlay(self._rendered[i], self.label, self.TAGS.get(phase, ""), clock, shown)
            self._shown = {(i, phase): image}
        return self._shown[(i, phase)]


def frame_plan(motion, suffix: str, numbered: bool, fps: float) -> list[tuple[int, str]]:
    """(state index, phase) of every frame of a video of the ``motion`` frames (state indices):
    in an MP4 each hold is :data:`HOLD_SECONDS` of whole frames, in a GIF one long frame; a
    numbered PNG series has the motion alone, a still the last state."""
    hold = int(math.ceil(HOLD_SECONDS * fps - 1e-9))
    moving = [(int(i), "motion") for i in motion]
    first, last = int(motion[0]), int(motion[-1])
    if suffix == ".mp4":
        return [(first, "start")] * hold + moving + [(last, "end")] * hold
    if suffix == ".gif":
        plan = [(first, "start")] + moving + [(last, "end")]
        check_limit("gif_frames", len(plan), "a GIF's frame count")  # encoded in memory: all held at once
        return plan
    return moving if numbered else [(last, "still")]


@_fork_warning_ignored
def render_states(
    model: mujoco.MjModel,
    times,
    qpos,
    path,
    fps: float | None = None,
    size=DEFAULT_SIZE,
    trace: bool = True,
    progress=None,
    speed: float | None = None,
    label: str = "",
) -> dict:
    """Render the recorded states (times (n,) s, qpos (n, nq)) to ``path`` (``.mp4``, ``.gif``,
    ``.png`` or a numbered ``.png`` pattern, see the module docstring) at ``speed`` (a fraction of
    real time within the ``speed`` limit; default :func:`default_speed`), ``fps`` frames per second
    on screen (default 30, 25 for a GIF), with ``label`` (e.g. the case and method) in the overlay.
    ``progress(done, total)`` follows the frames. Returns what was written: ``path``, ``files``
    (every file), ``frames`` (frames written), ``fps``, ``speed``, ``seconds`` on screen,
    ``size``. Raises :class:`~capaman_sim.errors.CapamanError` for a bad path, rate or speed,
    :class:`RenderingUnavailable` without OpenGL, :class:`~capaman_sim.fileio.WriteError`."""
    path = Path(path)
    suffix, numbered = video_format(path)
    times, qpos = np.asarray(times, dtype=float), np.asarray(qpos)
    if len(times) == 0:
        raise CapamanError("nothing to render: no recorded states")
    speed = default_speed(float(times[-1] - times[0])) if speed is None else check_limit("speed", speed, "the speed")
    fps = float(fps or (GIF_FPS if suffix == ".gif" else DEFAULT_FPS))
    if not fps > 0:
        raise CapamanError(f"frames per second must be positive, got {fps:g}")
    check_limit("fps", fps, "frames per second")
    motion = frame_indices(times, fps / speed)
    plan = frame_plan(motion, suffix, numbered, fps)
    camera_size = (int(size[0]), int(size[1]))
    renderer = FrameRenderer(model, camera_size, camera=framed_camera(model, qpos[motion], camera_size))
    try:
        shots = _Shots(renderer, times, qpos, motion, trace, label, speed)
        if suffix == ".mp4":
            files, seconds = [path], write_mp4(path, plan, shots.image, fps, progress) / fps
        elif suffix == ".gif":
            files, seconds = [path], write_gif(path, plan, shots.image, fps, HOLD_SECONDS, progress)
        else:
            files, seconds = write_pngs(path, plan, shots.image, numbered, progress), len(plan) / fps
    finally:
        renderer.close()
    return {
        "path": str(path),
        "files": [str(f) for f in files],
        "frames": len(plan),
        "fps": fps,
        "speed": speed,
        "seconds": seconds,
        "size": list(camera_size),
    }


def describe_written(info: dict) -> str:
    """What :func:`render_states` wrote, for a message: the file, or the first and last of a
    numbered series."""
    files = info["files"]
    if len(files) > 1:
        return (
            f"{files[0]} .. {files[-1]} ({len(files)} PNG frames at {info['fps']:g} frames/s, speed x{info['speed']:g})"
        )
    if Path(files[0]).suffix.lower() == ".png":
        return f"{files[0]} (a still: the end pose with the platform centre's path)"
    return (
        f"{files[0]} ({info['frames']} frames, {info['seconds']:.1f} s on screen at {info['fps']:g} frames/s, "
        f"speed x{info['speed']:g} of real time)"
    )

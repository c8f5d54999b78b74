"""Offscreen rendering of recorded states: MP4 (imageio's bundled ffmpeg), GIF and PNG stills.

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
  :data:`FILL` of the frame; the platform centre's path up to the current frame drawn as a trace.

MP4 frames follow at ``fps`` (default 30); GIF frames at 25 frames/s by default (GIF delays come
in 10 ms units, so 40 ms is exact), each hold being one frame shown for 500 ms. A ``.png`` path
writes one still, the end pose with the whole trace, to exactly that file; a name with a printf
pattern (``frame_%04d.png``) writes every frame of the motion, numbered from 0.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import math
import re
import warnings
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ..errors import CapamanError
from ..fileio import WriteError, atomic_path, atomic_write
from ..limits import check_limit
from .gl import gl_errors

DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30.0  # MP4 and PNG sequences
GIF_FPS = 25.0  # GIF delays are multiples of 10 ms: 40 ms per frame is exact
MIN_SCREEN_SECONDS = 3.0  # the default speed makes the motion last at least this long on screen
HOLD_SECONDS = 0.5  # first and last pose held this long
VIEW = (180.0, -30.0)  # camera azimuth and elevation (deg): from leg 1's side, all three legs seen
FILL = 0.9  # the larger projected extent of the robot spans this fraction of the frame
TRACE_RGBA = np.array([1.0, 0.75, 0.1, 1.0], dtype=np.float32)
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


def robot_geoms(model: mujoco.MjModel) -> list[int]:
    """Every geom but planes and height fields (the floor): what the camera frames."""
    return [
        g
        for g in range(model.ngeom)
        if int(model.geom_type[g]) not in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
    ]


def _sphere_points(n: int = 32) -> np.ndarray:
    """n nearly uniform unit vectors (Fibonacci sphere)."""
    k = np.arange(n) + 0.5
    polar, turn = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    return np.column_stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)])


def geom_surface_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Points on geom ``g``'s surface in its own frame (box corners exact, curves sampled)."""
    G, size = mujoco.mjtGeom, model.geom_size[g].astype(float)
    kind = int(model.geom_type[g])
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    if kind == G.mjGEOM_BOX:
        return corners * size
    if kind == G.mjGEOM_CYLINDER:
        angle = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        ring = size[0] * np.column_stack([np.cos(angle), np.sin(angle)])
        return np.vstack([np.column_stack([ring, np.full(len(ring), z)]) for z in (-size[1], size[1])])
    if kind == G.mjGEOM_CAPSULE:
        ball = _sphere_points() * size[0]
        return np.vstack([ball + [0, 0, size[1]], ball - [0, 0, size[1]]])
    if kind == G.mjGEOM_SPHERE:
        return _sphere_points() * size[0]
    if kind == G.mjGEOM_ELLIPSOID:
        return _sphere_points() * size
    if kind == G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        start = int(model.mesh_vertadr[mesh])
        return model.mesh_vert[start : start + int(model.mesh_vertnum[mesh])].astype(float)
    return model.geom_aabb[g, :3] + corners * model.geom_aabb[g, 3:]


def robot_points(model: mujoco.MjModel, states) -> np.ndarray:
    """World surface points (m, 3) of every robot geom at every state of ``states`` (n, nq)."""
    geoms = robot_geoms(model)
    local = {g: geom_surface_points(model, g) for g in geoms}
    data = mujoco.MjData(model)
    points = []
    for qpos in np.atleast_2d(states):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        points += [data.geom_xpos[g] + local[g] @ data.geom_xmat[g].reshape(3, 3).T for g in geoms]
    return np.concatenate(points) if points else np.zeros((1, 3))


def _camera_axes(azimuth: float, elevation: float):
    """Forward, right and up unit vectors of MuJoCo's free camera (deg)."""
    a, e = np.radians(azimuth), np.radians(elevation)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def projected_extent(points, lookat, distance, azimuth, elevation, fovy_deg, aspect):
    """Lower and upper corners, in normalised image coordinates ([-1, 1], x right, y up), of
    ``points`` seen by a free camera looking at ``lookat`` from ``distance`` (m)."""
    forward, right, up = _camera_axes(azimuth, elevation)
    d = points - (lookat - distance * forward)
    depth = d @ forward
    half = np.tan(np.radians(fovy_deg) / 2)
    image = np.column_stack([(d @ right) / (depth * half * aspect), (d @ up) / (depth * half)])
    return image.min(axis=0), image.max(axis=0)


def framed_camera(model: mujoco.MjModel, states, size=DEFAULT_SIZE, view=VIEW, fill: float = FILL) -> mujoco.MjvCamera:
    """A free camera at ``view`` (azimuth, elevation in deg) that centres the robot over all of
    ``states`` (n, nq; at most about 30 are used, the last always) and places it at the distance
    where the larger projected extent spans ``fill`` of the frame (bisection on the distance,
    then the look-at point moved to centre the projection, repeated until it stays)."""
    width, height = size
    aspect = width / height
    states = np.atleast_2d(states)
    step = max(1, len(states) // 30)
    points = robot_points(model, np.vstack([states[::step], states[-1:]]))
    fovy = float(model.vis.global_.fovy)
    azimuth, elevation = view
    _, right, up = _camera_axes(azimuth, elevation)
    lookat = 0.5 * (points.min(axis=0) + points.max(axis=0))
    distance = 2.0 * float(np.linalg.norm(np.ptp(points, axis=0))) + 1e-3
    for _ in range(8):
        near, far = 1e-3, 20.0 * distance
        for _ in range(30):  # to 2e-9 of the starting bracket
            distance = 0.5 * (near + far)
            lo, hi = projected_extent(points, lookat, distance, azimuth, elevation, fovy, aspect)
            if max(hi - lo) / 2 > fill:
                near = distance
            else:
                far = distance
        lo, hi = projected_extent(points, lookat, distance, azimuth, elevation, fovy, aspect)
        centre = 0.5 * (lo + hi)
        half = np.tan(np.radians(fovy) / 2) * distance
        shift = right * centre[0] * half * aspect + up * centre[1] * half
        lookat = lookat + shift
        if np.linalg.norm(shift) < 1e-6:
            break
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance = distance
    camera.azimuth, camera.elevation = azimuth, elevation
    return camera


@functools.lru_cache(maxsize=8)
def _font(pixels: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=pixels)  # Pillow's bundled scalable font


def overlay(
    frame: np.ndarray, top_left: str = "", top_right: str = "", bottom_left: str = "", bottom_right: str = ""
) -> np.ndarray:
    """``frame`` (h, w, 3) uint8 with white text on translucent dark boxes in its corners; the
    font (Pillow's bundled scalable one) is 4.2 % of the frame height."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame).convert("RGBA")
    layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    width, height = image.size
    font = _font(max(10, round(0.042 * height)))
    pad = max(3, round(0.012 * height))
    for text, (vertical, horizontal) in (
        (top_left, "tl"),
        (top_right, "tr"),
        (bottom_left, "bl"),
        (bottom_right, "br"),
    ):
        if not text:
            continue
        x0, y0, x1, y1 = draw.multiline_textbbox((0, 0), text, font=font)
        x = pad if horizontal == "l" else width - (x1 - x0) - 3 * pad
        y = pad if vertical == "t" else height - (y1 - y0) - 3 * pad
        draw.rounded_rectangle(
            [x, y, x + (x1 - x0) + 2 * pad, y + (y1 - y0) + 2 * pad], radius=pad, fill=(0, 0, 0, 140)
        )
        draw.multiline_text((x + pad - x0, y + pad - y0), text, font=font, fill=(255, 255, 255, 255))
    return np.asarray(Image.alpha_composite(image, layer).convert("RGB"))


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
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.0015, a, b)
                scene.ngeom += 1

    def render(self, qpos, trace=None) -> np.ndarray:
        """One frame of state ``qpos``; ``trace`` (n, 3) world points drawn as a polyline."""
        self._scene(qpos, trace)
        return self.renderer.render().copy()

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
    ``size``."""
    path = Path(path)
    suffix, numbered = video_format(path)
    times, qpos = np.asarray(times, dtype=float), np.asarray(qpos)
    if len(times) == 0:
        raise CapamanError("nothing to render: no recorded states")
    duration = float(times[-1] - times[0])
    speed = default_speed(duration) if speed is None else check_limit("speed", speed, "the speed")
    fps = float(fps or (GIF_FPS if suffix == ".gif" else DEFAULT_FPS))
    if not fps > 0:
        raise CapamanError(f"frames per second must be positive, got {fps:g}")
    check_limit("fps", fps, "frames per second")
    motion = frame_indices(times, fps / speed)
    hold = int(math.ceil(HOLD_SECONDS * fps - 1e-9))
    # (state index, phase): the holds are whole frames in an MP4, one long frame in a GIF
    if suffix == ".mp4":
        plan = [(motion[0], "start")] * hold + [(i, "motion") for i in motion] + [(motion[-1], "end")] * hold
    elif suffix == ".gif":
        plan = [(motion[0], "start")] + [(i, "motion") for i in motion] + [(motion[-1], "end")]
        check_limit("gif_frames", len(plan), "a GIF's frame count")  # encoded in memory: all held at once
    elif numbered:
        plan = [(i, "motion") for i in motion]
    else:
        plan = [(motion[-1], "still")]
    import imageio.v2 as imageio
    import imageio.v3 as iio

    camera_size = tuple(int(s) for s in size)
    renderer = FrameRenderer(model, camera_size, camera=framed_camera(model, qpos[motion], camera_size))
    files, frames, delays = [], 0, []
    try:
        centres = {int(i): renderer.platform_centre(qpos[i]) for i in motion}
        # an MP4 is encoded under a temporary name and moved into place once checked; a GIF and
        # PNG stills are encoded in memory and written atomically: no half-written video is left
        with atomic_path(path) if suffix == ".mp4" else contextlib.nullcontext() as temp:
            writer = (
                imageio.get_writer(
                    temp, fps=fps, codec="libx264", quality=7, macro_block_size=1, ffmpeg_log_level="quiet"
                )
                if temp is not None
                else None
            )
            gif_frames: list[np.ndarray] = []
            previous: tuple[tuple[object, str] | None, Any] = (None, None)  # (state, phase) and its image
            try:
                for k, (i, phase) in enumerate(plan):
                    if previous[0] != (i, phase):  # a held pose is rendered once
                        shown = [centres[int(j)] for j in motion if j <= i] if trace else None
                        image = renderer.render(qpos[i], np.array(shown) if shown else None)
                        clock = f"t = {times[i] - times[0]:.3f} s / {duration:.3f} s"
                        tag = {"start": "start (held)", "end": "end (held)", "still": "end pose, path traced"}.get(
                            phase, ""
                        )
                        image = overlay(image, label, tag, clock, "" if phase == "still" else speed_label(speed))
                        previous = ((i, phase), image)
                    image = previous[1]
                    if writer is not None:
                        writer.append_data(image)
                    elif suffix == ".gif":
                        gif_frames.append(image)
                        delays.append(1000.0 * HOLD_SECONDS if phase in ("start", "end") else 1000.0 / fps)
                    else:
                        target = path.with_name(path.name % k) if numbered else path
                        atomic_write(target, iio.imwrite("<bytes>", image, extension=".png"))
                        files.append(target)
                    frames += 1
                    if progress is not None:
                        progress(k + 1, len(plan))
            except OSError as exc:  # imageio's broken pipe to ffmpeg: the reason is on the disk
                raise _video_failure(path, temp, exc) from None
            finally:
                if writer is not None:
                    try:
                        writer.close()
                    except OSError:
                        pass  # reported just above, or found by the frame count below
            if temp is not None:
                _check_frames(path, temp, frames)
        if suffix == ".gif":  # imageio's pillow writer takes the delays in milliseconds
            atomic_write(path, iio.imwrite("<bytes>", np.stack(gif_frames), extension=".gif", duration=delays, loop=0))
        if suffix != ".png":
            files = [path]
    finally:
        renderer.close()
    seconds = sum(delays) / 1000.0 if suffix == ".gif" else frames / fps
    return {
        "path": str(path),
        "files": [str(f) for f in files],
        "frames": frames,
        "fps": fps,
        "speed": speed,
        "seconds": seconds,
        "size": list(camera_size),
    }


def _check_frames(path: Path, temp: Path, count: int) -> None:
    """Refuse an MP4 that does not hold all its ``count`` frames: ffmpeg on a full disk returns
    normally with a short file."""
    import imageio_ffmpeg

    try:
        written, _ = imageio_ffmpeg.count_frames_and_secs(str(temp))
    except (RuntimeError, OSError):  # ffmpeg cannot read back what it wrote
        written = -1
    if written != count:
        raise _video_failure(path, temp, None, f"the video holds {max(written, 0)} of {count} frames")


def _video_failure(path: Path, temp: Path | None, exc: OSError | None, detail: str = "ffmpeg failed") -> WriteError:
    """One line for a video that could not be written: the disk's reason if it has one."""
    import shutil

    try:
        full = shutil.disk_usage((temp or path).parent).free < (1 << 20)
    except OSError:
        full = False
    reason = "No space left on device" if full else (exc.strerror if exc is not None and exc.strerror else detail)
    return WriteError(f"cannot write {path}: {reason}")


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

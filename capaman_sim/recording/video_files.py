"""Rendered frames to files: an MP4 (imageio's bundled ffmpeg, libx264), a GIF or PNG images.

Each writer takes a ``plan`` of (state index, phase) pairs, one a frame, and ``image(i, phase)``,
the (h, w, 3) uint8 frame of one; ``progress(done, total)`` follows the frames. No half-written
file is left: an MP4 is encoded under a temporary name and moved into place once it holds every
frame; a GIF and PNG images are encoded in memory and written atomically. A file that cannot be
written raises :class:`~capaman_sim.fileio.WriteError`, in one line.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..fileio import WriteError, atomic_path, atomic_write

Frame = Callable[[int, str], np.ndarray]  # image(state index, phase) -> (h, w, 3) uint8


def write_mp4(path: Path, plan, image: Frame, fps: float, progress=None) -> int:
    """Encode the frames of ``plan`` to an MP4 under a temporary name, moved onto ``path`` once it
    holds every frame (no half-written video is left); returns the frame count. libx264's
    ``veryfast`` preset at ``quality`` 7 (CRF 15): frames as close to the rendered ones as the
    default preset's (``docs/benchmarks.md``) at half the encoder's time."""
    import imageio.v2 as imageio

    with atomic_path(path) as temp:
        writer = imageio.get_writer(
            temp,
            fps=fps,
            codec="libx264",
            quality=7,
            macro_block_size=1,
            ffmpeg_log_level="quiet",
            output_params=["-preset", "veryfast"],
        )
        try:
            for k, (i, phase) in enumerate(plan):
                writer.append_data(image(i, phase))
                if progress is not None:
                    progress(k + 1, len(plan))
        except OSError as exc:  # imageio's broken pipe to ffmpeg: the reason is on the disk
            raise _video_failure(path, temp, exc) from None
        finally:
            try:
                writer.close()
            except OSError:
                pass  # reported just above, or found by the frame count below
        _check_frames(path, temp, len(plan))
    return len(plan)


def write_gif(path: Path, plan, image: Frame, fps: float, hold: float, progress=None) -> float:
    """Encode the frames of ``plan`` to a GIF in memory and write it atomically, the holds shown
    ``hold`` seconds each; returns its seconds on screen."""
    import imageio.v3 as iio

    frames, delays = [], []  # imageio's pillow writer takes the delays in milliseconds
    for k, (i, phase) in enumerate(plan):
        frames.append(image(i, phase))
        delays.append(1000.0 * hold if phase in ("start", "end") else 1000.0 / fps)
        if progress is not None:
            progress(k + 1, len(plan))
    atomic_write(path, iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=delays, loop=0))
    return sum(delays) / 1000.0


def write_pngs(path: Path, plan, image: Frame, numbered: bool, progress=None) -> list[Path]:
    """Write each frame of ``plan`` as a PNG, atomically: to ``path`` itself, or numbered from 0
    when ``path`` is a pattern; returns the files written."""
    import imageio.v3 as iio

    files = []
    for k, (i, phase) in enumerate(plan):
        target = path.with_name(path.name % k) if numbered else path
        atomic_write(target, iio.imwrite("<bytes>", image(i, phase), extension=".png"))
        files.append(target)
        if progress is not None:
            progress(k + 1, len(plan))
    return files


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

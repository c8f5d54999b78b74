"""What a command writes: the check, before a long run, that every output can be written and
overwrites no input, and the JSON documents it writes."""

from __future__ import annotations

import os
from pathlib import Path


def check_outputs(outputs: dict, inputs: dict | None = None, folders: dict | None = None) -> None:
    """Before a long run: every output file ({option: path or None}) and folder can be written,
    and none of them names an input ({option: path or None}) or another output. A ``--video``
    follows :func:`capaman_sim.recording.rendering.video_format` (a numbered PNG pattern is
    checked on its first frame, in its folder, which is made); an MP4 needs ffmpeg. Raises
    :class:`~capaman_sim.errors.CapamanError` naming the option."""
    from capaman_sim.fileio import check_writable, check_writable_dir, refuse_same_paths

    refuse_same_paths({**outputs, **(folders or {})}, inputs)
    for option, path in outputs.items():
        if not path:
            continue
        if option == "--video":
            _check_video(Path(path))
        else:  # a JSON document may go to a device or FIFO (/dev/null, /dev/stdout); logs not
            check_writable(path, stream_ok=option == "--json")
    for path in (folders or {}).values():
        if path:
            check_writable_dir(path)


def _check_video(path: Path) -> None:
    """--video ``path`` has a video format, can be written, and ffmpeg is found for an MP4."""
    from capaman_sim.fileio import check_writable, check_writable_dir
    from capaman_sim.recording.rendering import video_format  # mujoco: the backend is chosen by now

    suffix, numbered = video_format(path, "--video")
    if suffix == ".mp4":
        _check_ffmpeg(path)
    if numbered:  # a numbered series, written into its folder (made)
        check_writable_dir(path.parent)
        check_writable(path.with_name(path.name % 0))
    else:
        check_writable(path)


def _check_ffmpeg(path: Path) -> None:
    """Refuse an MP4 when ffmpeg, which encodes it, cannot be found."""
    import shutil

    import imageio_ffmpeg

    from capaman_sim.errors import CapamanError

    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        exe = None
    if exe is None or not (os.path.isfile(exe) or shutil.which(exe)):
        raise CapamanError(
            f"--video {path.name}: an MP4 needs ffmpeg, which is not found"
            + (f" (IMAGEIO_FFMPEG_EXE={exe})" if exe else "")
            + ": install imageio-ffmpeg, or write .gif or .png"
        )


def write_json(path, document) -> None:
    """Write ``document`` to ``path`` (:func:`capaman_sim.fileio.write_json`) and say so."""
    from capaman_sim.fileio import write_json as write

    write(path, document)
    print(f"wrote {path}")

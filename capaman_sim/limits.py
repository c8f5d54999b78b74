"""Limits on every number that sizes work, checked before anything is allocated.

One table, :data:`LIMITS`, holds each limit with its unit and its reason (the README's "Limits"
table is this table); the command line, the readers of files and logs, and the library entry
points that size work (trajectory sampling, replays, rendering, optimiser budgets, seeds) all
check against it. A value outside its limit is a :class:`LimitError`, one line naming the value,
the range and the unit.

The reasons are measured on a 2-core machine: a replay of all modes runs about 3,300 steps/s
and holds about 5 kB per step; a log takes about 1 kB per step on disk and 6 kB per step when
read back; one evaluation grid's basis matrix holds samples x (N_p + 2) doubles.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TypeGuard

from .errors import CapamanError


@dataclass(frozen=True)
class Limit:
    low: float
    high: float
    unit: str
    reason: str


LIMITS = {
    "T": Limit(1e-3, 30.0, "s", "10x the optimisers' longest duration of 3 s"),
    "dt": Limit(
        1e-5,
        2e-3,
        "s",
        "a longer step makes the crank servos unstable, and the replay's stability "
        "check narrows it for stiff gains; a shorter one only costs time",
    ),
    "settle": Limit(0.0, 1.0, "s", "5x the default settling time"),
    "transient": Limit(
        0.0,
        1.0,
        "s",
        "a start window imposed on the feedback-alone figures; by default it is "
        "derived from the servo (14-15 ms on the optima, 0 with zero end accelerations)",
    ),
    "steps": Limit(
        1,
        200_000,
        "steps",
        "(T + settle) / dt: 6.7x the largest real run (3 s at 0.1 ms); at the "
        "limit a replay of all modes takes 1 min and 1.1 GB here, its log 0.2 GB, playing that back 1.3 GB",
    ),
    "points": Limit(4, 500, "points", "N_p: 6x the paper's 80; the interpolation inverse takes 0.2 s at 500"),
    "samples": Limit(
        2, 20_001, "samples", "5x the optimisers' check grid of 4,001; 0.15 s per evaluation at the limit"
    ),
    "grid": Limit(1, 10_000_000, "samples x (N_p + 2)", "one basis matrix at most 76 MiB (three are cached per grid)"),
    "fps": Limit(1.0, 240.0, "frames/s", "default 30"),
    "frames": Limit(1, 10_000, "frames", "about 3.5 min of rendering at 50 frames/s"),
    "gif_frames": Limit(1, 1_000, "frames", "a GIF is encoded in memory: 0.9 MB per 640 x 480 frame"),
    "video_pixels": Limit(16, 4096, "px", "video frame width or height (--size): MuJoCo's offscreen buffer"),
    "budget": Limit(1, 2_000_000, "evaluations", "50x the largest default, the GA's 40,000"),
    "seed": Limit(0, 2**32 - 1, "", "the seeds numpy, pymoo and cma all accept"),
    "workers": Limit(1, 256, "processes", "local worker processes of a sweep"),
    "kp": Limit(
        0, 1_000_000, "N m/rad", "servo stiffness of a log's run; default 10000 (feedback alone), 500 (feed-forward)"
    ),
    "kv": Limit(
        0, 10_000, "N m s/rad", "servo damping of a log's run; default 9.5 (feedback alone), 3.5 (feed-forward)"
    ),
    "weights": Limit(
        0,
        1_000_000,
        "",
        "K1, K2 of eq. 13: only their ratio moves the optimum (the paper's sum to 1); "
        "bounded so that f stays a finite number",
    ),
    "speed": Limit(
        1e-3,
        1e3,
        "x real time",
        "a video's playback speed: at 0.001 a 0.3 s motion lasts 5 min on screen, at 1000 a 30 s one is a single frame",
    ),
    "input_bytes": Limit(
        0,
        64 << 20,
        "bytes",
        "a trajectory, result or case file; the largest written (evaluate --json at 20,001 samples) is about 12 MB",
    ),
    "json_containers": Limit(
        0,
        1_000_000,
        "lists and objects",
        "in one JSON file (a trajectory or result): 5.5x "
        "the 180,027 of evaluate --json at 20,001 samples; 23 MB of empty lists took 0.7 GB",
    ),
    "case_bytes": Limit(
        0,
        256 << 10,
        "bytes",
        "a case file (TOML); the package's are under 1 kB, and Python's "
        "TOML parser takes up to 0.3 s of CPU at 256 KiB (40 s at 40 MiB)",
    ),
    "log_bytes": Limit(0, 4 << 30, "bytes", "an MCAP log on disk: 20x a log at the step limit (1 kB per step)"),
    "log_record_bytes": Limit(0, 64 << 20, "bytes", "one record of a log (a compressed chunk, an attachment)"),
    "log_chunk_bytes": Limit(0, 64 << 20, "bytes", "one chunk decompressed (foxglove writes 256 KiB)"),
    "log_total_bytes": Limit(0, 1 << 30, "bytes", "all chunks of a log decompressed (about 4 kB per step)"),
    "log_message_bytes": Limit(
        0,
        4 << 20,
        "bytes",
        "one message; a step's messages are about 1.3 kB, the scene holding every geom a few tens of kB",
    ),
    "log_messages": Limit(0, 1_000_000, "messages", "5 topics at the step limit"),
    "log_values": Limit(
        0,
        20_000_000,
        "values",
        "JSON values decoded from a log, all messages (a recorded step "
        "has 81 on its three topics: 1.2x the step limit); a decoded number takes 32 bytes, 25x "
        "its text",
    ),
    "log_message_containers": Limit(
        0, 64, "lists and objects", "in one decoded JSON message (a step's have at most 9)"
    ),
    "log_attachment_bytes": Limit(0, 32 << 20, "bytes", "one attachment: the MJCF (7 kB) or one mesh or texture"),
    "mjcf_chars": Limit(0, 1 << 20, "characters", "a log's MJCF; models/capaman.xml has 12 k"),
    "mjcf_elements": Limit(0, 10_000, "elements", "a log's MJCF; models/capaman.xml has 101"),
    "mjcf_depth": Limit(0, 64, "levels", "nesting of a log's MJCF; models/capaman.xml nests 7 deep"),
    "mjcf_assets_bytes": Limit(0, 64 << 20, "bytes", "all meshes and textures a log's model carries"),
    "texture_pixels": Limit(
        0, 1 << 22, "pixels", "one texture of a log's model (4 Mpx); a 30,000 px square one takes 5 GB to compile"
    ),
    "offscreen_pixels": Limit(0, 4096, "px", "offscreen width or height of a log's model"),
    "shadow_pixels": Limit(0, 8192, "px", "shadow map size of a log's model"),
    "arena_bytes": Limit(0, 256 << 20, "bytes", "<size memory> of a log's model"),
    "texture_pixels_total": Limit(
        0,
        1 << 23,
        "pixels",
        "all textures of a log's model, each use of an image "
        "counted (8 Mpx: about 0.2 GB to compile and upload); models/capaman.xml has 0.46 Mpx",
    ),
    "mjcf_keys": Limit(
        0,
        1_000,
        "keyframes",
        "<size nkey> of a log's model (models/capaman.xml has 1); nkey = 1,000,000 compiles for more than 10 min",
    ),
    "mjcf_user": Limit(
        -1, 100, "values", "<size nuser_*> of a log's model (-1: from the data); nuser_geom = 10,000,000 takes 5 GB"
    ),
    "mjcf_userdata": Limit(-1, 1_000_000, "values", "<size nuserdata> of a log's model: 8 MB"),
    "mjcf_constraints": Limit(
        -1,
        10_000,
        "",
        "<size njmax>, <size nconmax> of a log's model (-1: automatic); njmax = 1,000,000 cannot be allocated",
    ),
    "mjcf_custom_values": Limit(0, 1_000_000, "values", "all <custom><numeric size> of a log's model: 8 MB"),
    "mjcf_iterations": Limit(
        0,
        1_000,
        "iterations",
        "solver iterations of a log's model (<option iterations>, "
        "ls_, noslip_, ccd_, sdf_): 10x MuJoCo's default 100; each costs time at every step",
    ),
    "render_quality": Limit(
        0,
        256,
        "",
        "<visual><quality> numslices, numstacks, numquads, offsamples of a "
        "log's model (defaults 28, 16, 4, 4); numslices = 20,000 takes 7 GB to render",
    ),
}


class LimitError(CapamanError):
    """A number that sizes work is outside its limit (:data:`LIMITS`)."""


def _format(value: float) -> str:
    if isinstance(value, int):
        if abs(value) >= 10**15:
            return f"an integer of {len(str(abs(value)))} digits"
        return f"{value:,}" if abs(value) >= 10_000 else str(value)
    return f"{value:g}"


def limit_text(name: str) -> str:
    """'0.001..30 s': the range of limit ``name`` in words."""
    limit = LIMITS[name]
    return f"{_format(limit.low)}..{_format(limit.high)} {limit.unit}".rstrip()


def is_finite_number(x: object) -> TypeGuard[float]:
    """A finite int or float as JSON or TOML gives it, not a boolean (true is 1 to Python)."""
    if isinstance(x, int) and not isinstance(x, bool):
        return x.bit_length() <= 1023  # an integer beyond a float's range (401 digits) is not finite as a float
    return isinstance(x, float) and math.isfinite(x)


def limit_high(name: str) -> int:
    """The upper end of limit ``name`` as a whole number (a size, a count)."""
    return int(LIMITS[name].high)


def check_limit(name: str, value, what: str | None = None):
    """``value`` if it is a finite number within limit ``name``, else :class:`LimitError` naming
    ``what`` (default: the limit's name), the value and the range. Works for ints of any size."""
    limit = LIMITS[name]
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if number:
        value = int(value) if isinstance(value, numbers.Integral) else float(value)
    if number and isinstance(value, float) and not math.isfinite(value):
        raise LimitError(f"{what or name} = {value} is not a finite number")
    if not number:
        raise LimitError(f"{what or name} = {repr(value)[:40]} is not a number")
    if not limit.low <= value <= limit.high:
        raise LimitError(f"{what or name} = {_format(value)} is outside the limit {limit_text(name)}")
    return value


def check_steps(duration: float, timestep: float, settle: float = 0.0, what: str = "the replay") -> int:
    """The simulated steps of a run, (T + settle) / dt, refused above the step limit before
    anything is allocated."""
    steps = math.floor(duration / timestep + 1e-9) + 1 + round(settle / timestep)
    high = LIMITS["steps"].high
    if steps > high:
        raise LimitError(
            f"{what} would take (T + settle) / dt = ({duration:g} s + {settle:g} s) / {timestep:g} s = "
            f"{steps:,} steps, more than the limit of {high:,}"
        )
    return steps

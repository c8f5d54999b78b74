"""The argparse types of the command's options: each parses one option's text or refuses it with
the message argparse prints after the option's name."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from typing import Any

from optimize import METHODS

from .status import EXIT_USAGE


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump)."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"capaman: error: {message} (see '{self.prog} --help')\n")


def integer(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    return value


def _float(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None


def seconds(text: str) -> float:
    return _float(text, "a number of seconds")


def number(text: str) -> float:
    return _float(text, "a number")


def limited(parse: Callable[[str], Any], limit: str) -> Callable[[str], Any]:
    """An argparse type: ``parse`` the text, then refuse it outside limit ``limit`` of
    :data:`capaman_sim.limits.LIMITS` (argparse prints the option, then this message)."""
    from capaman_sim.limits import LIMITS, limit_text

    def convert(text: str):
        value = parse(text)
        if not (math.isfinite(value) and LIMITS[limit].low <= value <= LIMITS[limit].high):
            raise argparse.ArgumentTypeError(
                f"{text} is outside the limit {limit_text(limit)} ({LIMITS[limit].reason})"
            )
        return value

    convert.__name__ = parse.__name__  # argparse names the type in its messages
    return convert


def path(text: str) -> str:
    """A file or folder path: an empty one names nothing and is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path")
    return text


def file_path(text: str) -> str:
    """An output file's path: not empty, and not a folder's name (a trailing separator would be
    dropped by ``pathlib`` and the file written beside it, or over a file)."""
    text = path(text)
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"'{text}' names a folder (it ends in '/'), not a file")
    return text


def dask_address(text: str) -> str:
    """A Dask scheduler address: an empty one would silently run locally."""
    if not text.strip() or not text.isprintable():
        raise argparse.ArgumentTypeError(f"{text!r} is not a scheduler address (such as tcp://127.0.0.1:8786)")
    return text.strip()


def method(text: str) -> str:
    """An optimiser name of :data:`optimize.METHODS`, or 'all' (a closed set)."""
    if text not in METHODS + ("all",):
        raise argparse.ArgumentTypeError(f"unknown method '{text}' (choose from {', '.join(METHODS)} or all)")
    return text


def size(text: str) -> tuple[int, int]:
    """A video frame size, 'WIDTHxHEIGHT' in pixels: '640x480' -> (640, 480), each side within
    the ``video_pixels`` limit."""
    from capaman_sim.limits import LIMITS, limit_text

    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an image size WIDTHxHEIGHT: {text!r}") from None
    limit = LIMITS["video_pixels"]
    if not (limit.low <= width <= limit.high and limit.low <= height <= limit.high):
        raise argparse.ArgumentTypeError(
            f"{text} is outside the limit {limit_text('video_pixels')} ({LIMITS['video_pixels'].reason})"
        )
    return width, height

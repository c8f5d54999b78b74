"""``capaman`` command line: parse (:mod:`capaman.parser`), dispatch to the command's body
(:mod:`capaman.commands`), and turn every way a run can end into its exit status. Degrees appear
only in the options and in case files; everything inside is SI.

Every user error ends as one line on stderr, ``capaman: error: ...``, and exit status 2. The
command is the one place that wires the packages together: ``capaman_sim`` (the analytic core,
its MuJoCo simulation and recording), ``optimize`` and ``validate``. They are imported inside the
commands, after the OpenGL backend for rendering has been settled (MuJoCo reads ``MUJOCO_GL``
when it is first imported).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from capaman_sim.errors import CapamanError
from capaman_sim.fileio import Terminated

from .parser import build_parser
from .status import EXIT_TERMINATED, EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``capaman ARGV`` (default: the process's arguments); returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error already printed on one line
        return int(exc.code or 0)  # argparse exits with an integer status
    if _renders(args):
        from capaman_sim.recording.gl import select_backend

        select_backend()  # before anything imports mujoco
    previous = _terminate_as_interrupt()
    try:
        return args.run(args)
    except Terminated:
        print("capaman: terminated (SIGTERM); what was recorded is finalised", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("capaman: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure, the libraries' own included, is one line and exit 2
        print(f"capaman: error: {error_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _renders(args: argparse.Namespace) -> bool:
    """Whether the command draws frames (and so needs an OpenGL backend)."""
    return args.command in ("render", "reproduce") or bool(getattr(args, "video", None))


def printable(text: str, limit: int = 2000) -> str:
    """``text`` on one line with no control character: each one shown as its Python escape
    (a newline as \\n, ESC as \\x1b), so that nothing a file or path holds reaches the terminal raw."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
    return text if len(text) <= limit else text[:limit] + "..."


def error_line(exc: BaseException) -> str:
    """The one line that reports ``exc`` after ``capaman: error: ``, control characters escaped:
    a :class:`CapamanError` as it says; the operating system's, the libraries' and the
    interpreter's own errors named by type, with the file the system names."""
    if isinstance(exc, CapamanError):
        text = str(exc)
    elif isinstance(exc, OSError):
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        reason = exc.strerror or str(exc) or type(exc).__name__
        text = f"{where}: {reason}" if where else f"{type(exc).__name__}: {reason}"
    elif isinstance(exc, RecursionError):
        text = "an input nests too deeply to be read (RecursionError)"
    elif isinstance(exc, ArithmeticError):  # FloatingPointError, ZeroDivisionError, OverflowError
        text = f"arithmetic error, {type(exc).__name__} ({exc})"
    elif isinstance(exc, MemoryError):
        text = "out of memory"
    else:  # a library's own exception (MuJoCo, Dask, the process pool, ...)
        module = type(exc).__module__.split(".")[0]
        text = f"{'' if module == 'builtins' else module + ' '}{type(exc).__name__}: {' '.join(str(exc).split())}"
    return printable(text)


def _raise_terminated(signum, frame) -> NoReturn:
    raise Terminated()


def _terminate_as_interrupt():
    """Make SIGTERM raise :class:`~capaman_sim.fileio.Terminated` (a KeyboardInterrupt) in the main
    thread while a command runs, so that it stops like Ctrl-C and finalises what it recorded.
    Returns the previous handler (None where no handler can be set: not the main thread)."""
    try:
        return signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # signal only works in the main thread
        return None

"""Files written so that a good file is never lost, and inputs read within their limits.

Every output of the package (JSON, reports, figures, videos, logs) is written to a temporary file
in the target's own directory -- the same file system, so that :func:`os.replace` is an atomic
rename -- flushed and fsync'ed, then moved over the target. On any failure the temporary file is
removed and the previous target is left as it was; a process killed outright (SIGKILL) leaves at
most a hidden ``.NAME.<16 hex>.tmp.SUFFIX`` beside it, which never replaces anything.

A symbolic link at an output path is **replaced, never followed**: the new file takes the link's
place and the file the link named is left as it was. Output names are predictable (results are
named by their settings), so following links would let anyone who can write into a shared output
folder aim a result at a file outside it; replacing the link is what the atomic rename does
anyway, and keeps a rerun into a folder with a stale link working (refusing it would not). An
existing target that is not a regular file (a device such as
``/dev/null``, a FIFO) is never replaced: :func:`atomic_write` writes a document straight into a
character device or FIFO (there is no previous file to keep, and a rename would put a regular
file in the device's place), and writers that open a file by name are refused it, since they seek
in their file or read it back.

* :func:`atomic_write` -- bytes or text; :func:`write_json` -- a JSON document, refused in one
  line if it holds NaN or an infinity (JSON has neither; every reader of this package refuses them);
* :func:`atomic_path` -- a temporary *path* for writers that open a file by name (matplotlib,
  imageio, foxglove); the temporary name keeps the target's suffix, from which they choose the
  format; :func:`save_figure` is it for a matplotlib figure;
* :func:`replaced_file` -- the path an output replaces (a link at it replaced, not followed);
* :func:`check_writable` -- before a long run: can a file be created where the output goes (its
  folder must exist)? :func:`check_writable_dir` -- the same for an output folder, made if missing;
* :func:`refuse_same_paths` -- no output may overwrite an input or another output;
* :class:`Terminated` -- SIGTERM delivered as an exception (the ``capaman`` command installs
  it), a :class:`KeyboardInterrupt`, so that a run stopped either way finalises what it recorded.

Errors are :class:`WriteError`, one line: ``cannot write PATH: <reason>``. Standard library only.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

from .errors import CapamanError
from .limits import check_limit


class WriteError(CapamanError):
    """An output that cannot be written, or an output path that would overwrite an input."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread by the handler the ``capaman`` command installs."""


_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process umask, read without changing it where the system tells it (Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _final_mode(path: Path) -> int:
    """The new file's permissions: the old file's, else 0666 less the umask (temporary files are
    created 0600, which would otherwise become the result's mode)."""
    try:
        info = os.lstat(path)
    except OSError:
        info = None
    if info is None or stat.S_ISLNK(info.st_mode):  # a link replaced: not the mode of what it named
        return 0o666 & ~_umask()
    return stat.S_IMODE(info.st_mode)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def write_error(path, exc: OSError) -> WriteError:
    """The one-line :class:`WriteError` of an :class:`OSError` met while writing ``path``."""
    return WriteError(f"cannot write {path}: {_reason(exc)}")


def temporary_name(path) -> Path:
    """A fresh hidden name beside ``path`` that keeps its suffix: ``.stem.<16 hex>.tmp<suffix>``."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{secrets.token_hex(8)}.tmp{path.suffix}")


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a directory; the rename itself is atomic
    finally:
        os.close(fd)


def commit_temporary(temp: Path, path: Path, mode: int | None = None) -> None:
    """fsync ``temp``, give it ``path``'s mode, rename it onto ``path``, fsync the directory.
    Raises :class:`OSError`."""
    fd = os.open(temp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(temp, _final_mode(path) if mode is None else mode)
    os.replace(temp, path)
    _fsync_directory(path.parent)


def remove_temporary(temp: Path) -> None:
    """Remove ``temp`` if it is there (best effort: a leftover hidden file replaces nothing)."""
    try:
        Path(temp).unlink()
    except OSError:
        pass


def _make_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise WriteError(f"cannot write {path}: {_blocker(path)} is not a directory") from None
    except OSError as exc:
        raise write_error(path, exc) from None


def _blocker(path: Path) -> Path:
    """The first existing ancestor of ``path`` that is not a directory (else its parent)."""
    return next((p for p in [path.parent, *path.parent.parents] if p.exists() and not p.is_dir()), path.parent)


_SPECIAL_KINDS = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)
STREAMS = ("a character device", "a FIFO")  # what atomic_write writes into directly


def special_kind(path) -> str | None:
    """What an existing ``path`` (links followed) is when it is neither a regular file nor a
    directory: 'a character device', 'a FIFO', 'a block device', 'a socket'; else None."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    return next((kind for test, kind in _SPECIAL_KINDS if test(mode)), None)


def replaced_file(path) -> Path:
    """The path that writing ``path`` replaces: ``path`` itself, a symbolic link at it included
    (the link is replaced, the file it names is never written). Raises :class:`WriteError` for a
    path that is, or links to, a device, FIFO or socket (atomic replacement would turn a device or
    FIFO into a regular file, or replace a system link such as /dev/stdout)."""
    path = Path(path)
    kind = special_kind(path)
    if kind is not None:
        raise WriteError(f"cannot write {path}: it is {kind}, not a regular file")
    return path


@contextlib.contextmanager
def atomic_path(path, commit_on: tuple = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends normally, move the file written
    there onto ``path``; when it raises, remove it and re-raise -- except for the exception types in
    ``commit_on``, for which what was written is moved into place first. An :class:`OSError`
    becomes a one-line :class:`WriteError`. A link at ``path`` is replaced, not followed
    (:func:`replaced_file`); a device or FIFO is refused; a missing folder is made."""
    shown, path = Path(path), replaced_file(path)
    _make_parent(path)
    temp = temporary_name(path)
    mode = _final_mode(path)
    try:
        try:
            yield temp
        except commit_on:
            if temp.exists():
                commit_temporary(temp, path, mode)
            raise
        commit_temporary(temp, path, mode)
    except OSError as exc:
        remove_temporary(temp)
        raise write_error(shown, exc) from None
    except BaseException:
        remove_temporary(temp)
        raise


def atomic_write(path, data, encoding: str = "utf-8") -> Path:
    """Write ``data`` (bytes or str) to ``path`` atomically; returns the path. Raises
    :class:`WriteError` in one line (the previous file, if any, is intact). Into an existing
    character device or FIFO (``/dev/null``, ``/dev/stdout``, a named pipe) the data is written
    directly, in one piece."""
    payload = data.encode(encoding) if isinstance(data, str) else bytes(data)
    if special_kind(path) in STREAMS:
        try:
            with open(path, "wb") as handle:
                handle.write(payload)
        except OSError as exc:
            raise write_error(path, exc) from None
        return Path(path)
    with atomic_path(path) as temp:
        with open(temp, "xb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
    return Path(path)


def _non_finite(value, where: str = "") -> str | None:
    """Where (a dotted key path) the first NaN or infinity of a JSON-ready document is, else None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else f"{where or 'the document'} = {value}"
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, (list, tuple)) else ()
    for key, item in items:
        found = _non_finite(item, f"{where}.{key}" if where else str(key))
        if found:
            return found
    return None


def json_text(document, indent: int | None = 1) -> str:
    """``document`` as JSON text; raises :class:`ValueError` naming the first NaN or infinity
    (which JSON does not have: Python would write ``NaN`` and ``Infinity``, which every reader of
    this package refuses)."""
    try:
        return json.dumps(document, indent=indent, allow_nan=False)
    except ValueError:
        where = _non_finite(document)
        if where is None:
            raise  # not a number's fault (a circular reference)
        raise ValueError(f"{where} is not a finite number") from None


def write_json(path, document, indent: int | None = 1) -> Path:
    """Write ``document`` as JSON to ``path`` (:func:`atomic_write`); a document holding NaN or
    an infinity is refused in one :class:`WriteError` naming where, and nothing is written."""
    try:
        text = json_text(document, indent)
    except ValueError as exc:
        raise WriteError(f"cannot write {path}: {exc}") from None
    return atomic_write(path, text)


def save_figure(figure, path, **savefig_options) -> Path:
    """``figure.savefig`` (matplotlib) to ``path`` atomically; the format follows the suffix."""
    with atomic_path(path) as temp:
        figure.savefig(temp, **savefig_options)
    return Path(path)


def check_writable(path, stream_ok: bool = False) -> Path:
    """Refuse early, before a long run, an output file that could not be created: its folder does
    not exist or cannot be written, the path is a directory, or it is a device or FIFO (accepted
    with ``stream_ok``, for outputs written by :func:`atomic_write`, if it can be opened for
    writing). Returns the path."""
    path = Path(path)
    if path.is_dir():
        raise WriteError(f"cannot write {path}: it is a directory")
    kind = special_kind(path)
    if kind is not None and stream_ok and kind in STREAMS:
        if not os.access(path, os.W_OK):
            raise WriteError(f"cannot write {path}: Permission denied")
        return path
    real = replaced_file(path)
    if not real.parent.is_dir():
        blocker = _blocker(real)
        if blocker.exists():
            raise WriteError(f"cannot write {path}: {blocker} is not a directory")
        raise WriteError(f"cannot write {path}: the folder {real.parent} does not exist")
    probe = temporary_name(real).with_suffix(".probe")
    try:
        with open(probe, "xb"):
            pass
    except OSError as exc:
        raise write_error(path, exc) from None
    remove_temporary(probe)
    return path


def check_writable_dir(folder) -> Path:
    """As :func:`check_writable`, for an output folder (made if missing)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WriteError(f"cannot write into {folder}: it is not a directory")
    _make_parent(folder / "probe")
    check_writable(folder / "probe")
    return folder


def same_file(a, b) -> bool:
    """Whether two paths name one file (an existing one by inode, else by resolved path)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # realpath, unlike Path.resolve, does not raise on a loop of links
        return os.path.realpath(a) == os.path.realpath(b)


def refuse_same_paths(outputs: dict, inputs: dict | None = None) -> None:
    """Raise :class:`WriteError` when an output path ({label: path or None}) names an input
    ({label: path or None}) or another output: a run must never overwrite what it reads or
    write two results into one file."""
    outs = [(label, path) for label, path in outputs.items() if path]
    ins = [(label, path) for label, path in (inputs or {}).items() if path]
    for i, (label, path) in enumerate(outs):
        for other, other_path in outs[:i] + ins:
            if same_file(path, other_path):
                raise WriteError(f"{label} and {other} name the same file {path}: give each output its own path")


def read_input(path, what: str = "file", limit: str = "input_bytes") -> bytes:
    """The bytes of an input file, refused above limit ``limit`` (default ``input_bytes``)
    before reading. Raises :class:`OSError` when it cannot be read."""
    path = Path(path)
    with open(path, "rb") as handle:
        size = os.fstat(handle.fileno()).st_size
        check_limit(limit, size, f"{what} {path}: its size")
        return handle.read(size + 1)


@contextlib.contextmanager
def staged_folder(folder, own: tuple = ()):
    """Write a whole output folder at once: yield a fresh hidden sibling of ``folder``
    (``.NAME.stage-<16 hex>``, same file system) to write into; when the block ends normally, it
    takes ``folder``'s place, so that ``folder`` only ever holds one complete run (its report
    never links a file of another run). The previous folder's entries named in ``own`` (what the
    writer makes) go with it; any other entry is moved into the new folder, unless the new run
    made one of that name. On any failure or interruption the stage is removed and ``folder`` is
    left as it was. Raises :class:`WriteError` in one line."""
    import shutil

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WriteError(f"cannot write into {folder}: it is not a directory")
    stage = folder.parent / f".{folder.name}.stage-{secrets.token_hex(8)}"
    try:
        stage.mkdir(parents=True)
    except OSError as exc:
        raise write_error(folder, exc) from None
    try:
        yield stage
        old = None
        if folder.is_dir():  # a previous run: set aside, its foreign entries carried over
            old = folder.parent / f".{folder.name}.replaced-{secrets.token_hex(8)}"
            os.replace(folder, old)
            for entry in old.iterdir():
                if entry.name not in own and not (stage / entry.name).exists() and not entry.name.startswith("."):
                    os.replace(entry, stage / entry.name)
        os.replace(stage, folder)
        _fsync_directory(folder.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise write_error(folder, exc) from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise

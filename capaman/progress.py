"""Progress of the command's long runs on stderr, with tqdm: which step of how many, the time
elapsed and the estimated time left.

Nothing shows for a run that ends within :data:`DELAY` seconds. On a terminal a bar is redrawn in
place; anywhere else (a log file, a pipe, CI) the same facts go out as whole lines, at most one
every :data:`LOG_INTERVAL` seconds and one at the end, so that a log shows the progress too
instead of a single line of carriage returns.
"""

from __future__ import annotations

import sys

DELAY = 2.0  # s: shorter runs show no progress
LOG_INTERVAL = 2.0  # s between progress lines in a log
TERMINAL_FORMAT = "{desc}: {percentage:3.0f}%|{bar:20}| {n_fmt}/{total_fmt} {unit} [{elapsed}<{remaining}]{postfix}"
LOG_FORMAT = "{desc}: {n_fmt}/{total_fmt} {unit} ({percentage:.0f} %), {elapsed} elapsed, ETA {remaining}{postfix}"


class _Lines:
    """A stream for tqdm that turns its in-place redraws (carriage returns) into whole lines."""

    def __init__(self, stream):
        self.stream, self.last = stream, None

    def write(self, text: str) -> None:
        text = text.replace("\r", "").strip()
        if text and text != self.last:  # closing redraws the last state once more
            self.stream.write(text + "\n")
            self.last = text

    def flush(self) -> None:
        self.stream.flush()


class Steps:
    """A progress display of ``total`` steps of ``unit`` labelled ``description``; call it with
    the steps done (and optionally a new total and a note on what runs now), use it as a context
    manager (closed on exit). :meth:`note` prints a line without breaking the display."""

    def __init__(self, description: str, total: int, unit: str = "steps", stream=None):
        from tqdm import tqdm

        stream = stream or sys.stderr
        self.terminal = bool(getattr(stream, "isatty", lambda: False)())
        self.stream = stream if self.terminal else _Lines(stream)
        self.bar = tqdm(
            total=max(int(total), 1),
            desc=description,
            unit=unit,
            file=self.stream,
            leave=True,
            dynamic_ncols=self.terminal,
            delay=DELAY,
            mininterval=0.1 if self.terminal else LOG_INTERVAL,
            bar_format=TERMINAL_FORMAT if self.terminal else LOG_FORMAT,
        )

    def __call__(self, done: int, total: int | None = None, text: str | None = None) -> None:
        if total is not None and int(total) != self.bar.total:
            self.bar.total = max(int(total), 1)
        if text is not None:
            self.bar.set_postfix_str(text, refresh=False)
        self.bar.update(max(0, min(int(done), self.bar.total) - self.bar.n))

    def note(self, text: str) -> None:
        if self.terminal:
            self.bar.write(text, file=self.stream)  # above the bar, which is redrawn below it
        else:
            self.stream.stream.write(text + "\n")  # a line of its own; no redraw of the progress line

    def close(self) -> None:
        self.bar.close()

    def __enter__(self) -> Steps:
        return self

    def __exit__(self, *exc) -> None:  # closed whatever happened; an exception goes on
        self.close()

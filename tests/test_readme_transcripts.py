"""The shell transcripts of the README and of docs/cli.md are what the commands print today.

Each ``$ capaman ...`` block of those pages is run, in order, in one scratch folder (a later
command reads what an earlier one wrote), with stdout and stderr merged as a terminal shows
them. A transcript line ``...`` stands for lines left out; every other line must appear, in
order, in the command's output: exactly, or, where it holds a measured time, with its numbers
masked (times depend on the machine; everything else the commands print is deterministic). A
figure below 1e-9 in magnitude is round-off (a signed work of 1e-14 J, an inverse-dynamics
residual of 1e-14) and matches any other round-off: its digits depend on the floating-point
library, not on the code.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = (README, ROOT / "docs" / "cli.md")  # every transcript a user reads: the README's, then the reference's
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
# lines that hold a wall time: "in 0.44 s", a table row under a "wall (s)" header, a compile time
TIMED = re.compile(
    r" in \d+(?:\.\d+)? s\b|\d s \(| s, [\d.]+ evaluations/s"
    r"|^\S+\s+\S+\s+[\d.]+\s+[\d.]+\s+[\d.]+\s+\d+\s+[\d.]+\s+(yes|no)$"
)
ANNOTATION = re.compile(r"\s+\(stderr\)$")


def transcripts() -> list[tuple[str, list[str]]]:
    """Every command of the README's ``$ ...`` blocks: (command, the lines shown after it)."""
    shown = []
    blocks = [block for page in PAGES for block in re.findall(r"```\n(\$ .*?)```", page.read_text(), re.S)]
    for block in blocks:
        for line in block.rstrip("\n").splitlines():
            if line.startswith("$ "):
                shown.append((line.removeprefix("$ "), []))
            else:
                shown[-1][1].append(ANNOTATION.sub("", line))
    return shown


def masked(line: str) -> str:
    """The line with its numbers masked and its spacing collapsed: a right-aligned time column
    that gains a digit (8.14 s here, 19.94 s on a loaded machine) shifts the spaces before it."""
    return re.sub(r"\s+", " ", NUMBER.sub("#", line)).strip()


def _round_off(match) -> str:
    value = float(match.group())
    return "(round-off)" if 0 < abs(value) < 1e-9 else match.group()


def exact(line: str) -> str:
    """The line with its round-off figures masked."""
    return NUMBER.sub(_round_off, line).rstrip()


def unmatched(shown: list[str], printed: list[str]) -> list[str]:
    """The lines of ``shown`` not found, in order, in ``printed`` (``...`` matches anything)."""
    missing, at = [], 0
    for line in shown:
        if line.strip() == "...":
            continue
        timed = bool(TIMED.search(line))
        for i in range(at, len(printed)):
            if exact(printed[i]) == exact(line) or (timed and masked(printed[i]) == masked(line)):
                at = i + 1
                break
        else:
            missing.append(line)
    return missing


def test_there_are_transcripts_of_the_main_commands():
    commands = [
        words[1] if not words[1].startswith("--") else words[3]
        for words in (command.split() for command, _ in transcripts())
        if words[0] == "capaman"
    ]
    assert {"evaluate", "replay", "play", "optimize", "calibrate"} <= set(commands)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_every_transcript_is_what_the_command_prints(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    stale = []
    for command, shown in transcripts():
        words = shlex.split(command)
        if words[:2] == ["mkdir", "-p"]:
            for folder in words[2:]:
                (tmp_path / folder).mkdir(parents=True, exist_ok=True)
            continue
        assert words[0] == "capaman", f"the README shows a command the test cannot run: {command}"
        argv = [sys.executable, "-m", "capaman", *words[1:]]
        run = subprocess.run(
            argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600
        )
        assert run.returncode == 0, f"{command}: exit {run.returncode}\n{run.stdout[-2000:]}"
        missing = unmatched(shown, run.stdout.splitlines())
        if missing:
            stale.append(
                f"$ {command}\n  README shows, not printed:\n    "
                + "\n    ".join(missing)
                + "\n  printed:\n    "
                + "\n    ".join(run.stdout.splitlines())
            )
    assert not stale, "README transcripts out of date:\n" + "\n".join(stale)

"""The command's exit statuses, and the status of a run's validation verdicts."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from validate.verdict import Verdict

EXIT_FIGURE = 1  # a validation figure exceeds its tolerance
EXIT_USAGE = 2  # bad input or a failed run
EXIT_TERMINATED = 128 + 15  # stopped by SIGTERM, as a shell reports it


def verdict_status(title: str, verdicts: Iterable[Verdict]) -> int:
    """0 when every verdict passed (``all_passed``); else each failing figure and what to try on
    stderr, and :data:`EXIT_FIGURE`. The status follows ``all_passed`` alone, never the lines."""
    from validate.presentation import failure_lines

    failing = [verdict for verdict in verdicts if not verdict.all_passed]
    for verdict in failing:
        lines = failure_lines(verdict) or [
            "figures "
            + ", ".join(f"'{key}'" for key, ok in verdict.passed.items() if not ok)
            + " exceed their tolerances"
        ]
        for line in lines:
            print(f"capaman: {title}: {line}", file=sys.stderr)
    return EXIT_FIGURE if failing else 0

"""The bookkeeping every optimiser shares: the evaluations spent against a budget and the best
feasible point found, with its history and progress output (:class:`Tracker`)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .problem import PENALTY, TrajectoryProblem

FINITE_CAP = 1e3  # stands for +inf (outside the workspace) where an optimiser needs a number


class Tracker:
    """Counts evaluations and keeps the best feasible f with its history and progress output.

    ``problem`` scores the candidates (:meth:`penalised_f`); ``budget`` is the number of
    evaluations the run may make; ``label`` names the run in progress lines, sent to
    ``progress`` (a callable taking one string) at most twice a second, or nowhere when None.
    """

    def __init__(
        self, problem: TrajectoryProblem, budget: int, label: str, progress: Callable[[str], object] | None = None
    ):
        self.problem, self.budget, self.label, self.progress = problem, int(budget), label, progress
        self.evaluations, self.best_f, self.best_x = 0, np.inf, None
        self.history: list[list[float]] = []
        self.start = time.perf_counter()
        self._last_report = -1.0

    @property
    def exhausted(self) -> bool:
        return self.evaluations >= self.budget

    def remaining(self) -> int:
        """The evaluations the budget still allows (negative once it is overspent)."""
        return self.budget - self.evaluations

    def spend(self, count: int = 1) -> None:
        """Count ``count`` evaluations made outside :meth:`penalised_f` (an exact objective with
        its gradient, say), against the budget."""
        self.evaluations += int(count)

    def wall(self) -> float:
        return time.perf_counter() - self.start

    def penalised_f(self, x) -> np.ndarray:
        """Penalised f of a batch of genes (B, n_var), capped at :data:`FINITE_CAP`, recording the
        best feasible candidate."""
        x = np.atleast_2d(x)
        scores = self.problem.evaluate(x)
        self.spend(len(x))
        feasible = np.where(scores.feasible, scores.objective, np.inf)
        i = int(np.argmin(feasible))
        if feasible[i] < self.best_f:
            self.best_f, self.best_x = float(feasible[i]), x[i].copy()
        self.history.append([self.evaluations, self.best_f, round(self.wall(), 4)])
        if self.progress is not None and self.wall() - self._last_report > 0.5:
            self._last_report = self.wall()
            self.progress(
                f"{self.label}: {self.evaluations} evaluations, best f = {self.best_f:.6f} on the "
                f"{self.problem.samples} samples searched"
            )
        penalised = scores.penalised(PENALTY)
        return np.where(np.isfinite(penalised), penalised, FINITE_CAP)

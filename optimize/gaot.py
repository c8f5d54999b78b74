"""A real-coded genetic algorithm in the manner of GAOT (Houck, Joines and Kay, 1995), the MATLAB
toolbox the paper used, written as a pymoo algorithm.

pymoo provides the machinery (problem evaluation of a whole population, seeding, termination,
callbacks, results); GAOT's operators exist in no library and are written here, after the GAOT
report and its ``floatGA`` defaults:

* selection: normalised geometric ranking (``normGeomSelect``), q = 0.08: the individual of rank r
  (1 = best) is drawn with probability q' (1 - q)^(r - 1), q' = q / (1 - (1 - q)^P);
* crossovers, each applied a fixed number of times per generation to random pairs of the selected
  population, the children replacing the parents: arithmetic (2), heuristic (2, 3 retries),
  simple one-point (2);
* mutations, each a fixed number of times per generation on random individuals: boundary (4),
  multi-non-uniform (6), non-uniform (4), uniform (4); non-uniform steps shrink as
  (r (1 - G / G_max))^b with b = 3.

GAOT is elitist: the best individual found so far survives into every generation (here, it
replaces the worst of the new population when it would be lost). As GAOT's ``ga.m`` ("make sure
we created a new solution before evaluating"), only the individuals a generation changed are
evaluated: a selected copy that no operator touched keeps its fitness. The search is the same, bit
for bit, as evaluating the whole population (tested); 200 individuals x 200 generations, GAOT's
nominal 40,000 evaluations, make about 2,300 (the result reports those actually made). The
initial population is uniform in the bounds (GAOT's ``initializega``), with the case's initial
trajectory as one individual so that the run starts no worse than f = 1.

Differences from GAOT left as they are: GAOT evaluates a crossover's children at once (here they
count as unknown, f = inf, for a later crossover of the same generation), and on a tie of fitness
its heuristic crossover takes the second parent as the better one.
"""

from __future__ import annotations

import numpy as np
from pymoo.core.algorithm import Algorithm
from pymoo.core.population import Population

CROSSOVERS = (("arithmetic", 2), ("heuristic", 2), ("simple", 2))
MUTATIONS = (("boundary", 4), ("multi_nonuniform", 6), ("nonuniform", 4), ("uniform", 4))


def normalised_geometric_selection(fitness: np.ndarray, count: int, q: float, rng) -> np.ndarray:
    """Indices of ``count`` individuals drawn by normalised geometric ranking (lower is better)."""
    order = np.argsort(fitness, kind="stable")
    P = len(fitness)
    weight = q / (1.0 - (1.0 - q) ** P) * (1.0 - q) ** np.arange(P)
    cumulative = np.cumsum(weight)
    cumulative[-1] = 1.0
    return order[np.searchsorted(cumulative, rng.random(count))]


def arithmetic_crossover(a, b, rng, **_):
    r = rng.random()
    return r * a + (1 - r) * b, (1 - r) * a + r * b


def heuristic_crossover(a, b, rng, fa, fb, xl, xu, retries=3, **_):
    """GAOT's ``heuristicXover``: the first child is better + r (better - worse), r ~ U[0, 1],
    drawn again up to ``retries`` times until it lies within the bounds, and the worse parent
    when no draw does; the second child is the better parent, always (both are copies)."""
    better, worse = (a, b) if fa <= fb else (b, a)
    for _ in range(retries):
        child = better + rng.random() * (better - worse)
        if np.all(child >= xl) and np.all(child <= xu):
            return child, better.copy()
    return worse.copy(), better.copy()


def simple_crossover(a, b, rng, **_):
    cut = int(rng.integers(1, len(a))) if len(a) > 1 else 0
    return np.concatenate([a[:cut], b[cut:]]), np.concatenate([b[:cut], a[cut:]])


def _nonuniform_step(x, xl, xu, rng, progress, b):
    r1, r2 = rng.random(np.shape(x)), rng.random(np.shape(x))
    step = (r2 * (1.0 - progress)) ** b
    return np.where(r1 < 0.5, x + (xu - x) * step, x - (x - xl) * step)


def mutate(kind: str, x, xl, xu, rng, progress: float, b: float = 3.0):
    """One GAOT mutation of individual ``x`` (a copy is returned)."""
    x = x.copy()
    if kind == "multi_nonuniform":
        return _nonuniform_step(x, xl, xu, rng, progress, b)
    i = int(rng.integers(len(x)))
    if kind == "boundary":
        x[i] = xl[i] if rng.random() < 0.5 else xu[i]
    elif kind == "uniform":
        x[i] = xl[i] + rng.random() * (xu[i] - xl[i])
    elif kind == "nonuniform":
        x[i] = _nonuniform_step(x[i], xl[i], xu[i], rng, progress, b)
    else:
        raise ValueError(f"unknown mutation {kind}")
    return x


CROSSOVER_FUNCTIONS = {"arithmetic": arithmetic_crossover, "heuristic": heuristic_crossover,
                       "simple": simple_crossover}


class GaotGA(Algorithm):
    """GAOT's floatGA as a pymoo algorithm (minimisation)."""

    def __init__(self, pop_size: int = 200, n_gen: int = 200, q: float = 0.08, crossovers=CROSSOVERS,
                 mutations=MUTATIONS, shape: float = 3.0, initial=None, evaluate_all: bool = False, **kwargs):
        super().__init__(**kwargs)
        self.pop_size, self.n_gen, self.q = int(pop_size), int(n_gen), float(q)
        self.evaluate_all = bool(evaluate_all)  # True: every individual every generation (same search, more work)
        self.crossovers, self.mutations, self.shape = crossovers, mutations, float(shape)
        self.initial = None if initial is None else np.asarray(initial, dtype=float)
        self.best_x, self.best_f = None, np.inf

    def _initialize_infill(self):
        xl, xu = self.problem.xl, self.problem.xu
        X = xl + self.random_state.random((self.pop_size, self.problem.n_var)) * (xu - xl)
        if self.initial is not None:
            X[0] = np.clip(self.initial, xl, xu)
        return Population.new(X=X)

    def _initialize_advance(self, infills=None, **kwargs):
        self._keep_best(infills)

    def _infill(self):
        rng, xl, xu = self.random_state, self.problem.xl, self.problem.xu
        F = self.pop.get("F")[:, 0]
        chosen = normalised_geometric_selection(F, self.pop_size, self.q, rng)
        parents = self.pop.get("X")[chosen]
        X, fit = parents.copy(), F[chosen].copy()
        for name, times in self.crossovers:
            for _ in range(times):
                i, j = rng.choice(self.pop_size, size=2, replace=False)
                X[i], X[j] = CROSSOVER_FUNCTIONS[name](X[i], X[j], rng, fa=fit[i], fb=fit[j], xl=xl, xu=xu)
                fit[i] = fit[j] = np.inf  # unknown until evaluated
        progress = min(self.n_iter / self.n_gen, 1.0)
        for name, times in self.mutations:
            for _ in range(times):
                i = int(rng.integers(self.pop_size))
                X[i] = mutate(name, X[i], xl, xu, rng, progress, self.shape)
        offspring = Population.new(X=X)
        if not self.evaluate_all:
            for i in np.flatnonzero(np.all(X == parents, axis=1)):
                offspring[i] = self.pop[chosen[i]].copy()  # its fitness and evaluated marks: not evaluated again
        return offspring

    def _advance(self, infills=None, **kwargs):
        F = infills.get("F")[:, 0]
        if self.best_x is not None and np.min(F) > self.best_f:
            worst = infills[int(np.argmax(F))]  # elitism: the best so far replaces the worst
            worst.set("X", self.best_x.copy())
            worst.set("F", np.array([self.best_f]))
        self.pop = infills
        self._keep_best(infills)

    def _keep_best(self, pop):
        F = pop.get("F")[:, 0]
        i = int(np.argmin(F))
        if F[i] <= self.best_f:
            self.best_f, self.best_x = float(F[i]), pop.get("X")[i].copy()

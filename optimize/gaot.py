"""GAOT's real-coded genetic algorithm (Houck, Joines and Kay, 1995; ``ga.m`` v1.10 and its
operator files), the MATLAB toolbox the paper used, as a pymoo algorithm.

pymoo provides the frame (seeding, the termination, callbacks, the evaluator that counts
evaluations); the generation itself runs on numpy arrays, each operator over all of its
applications at once. What each step does is read from GAOT's own source:

* **initial population** (``initializega``): every individual uniform in the bounds. The
  alternative ``seeding="initial"`` puts the case's initial trajectory in as individual 0 (the
  paper does not say which it did; GAOT does not do it).
* **generation** ``gen`` = 1, 2, ... (``ga.m``): the best of the population is kept aside; the
  population is selected anew; the crossovers, then the mutations, are applied to it in GAOT's
  order, each a fixed number of times at individuals drawn as ``round(rand*(popSize-1)+1)``
  (independently, so both parents may be the same, and the first and last slots have half the
  weight of the others); the children replace their parents' slots; last, the best kept aside
  replaces the new population's worst -- every generation, whether or not it survived.
* **termination** (``maxGenTerm``): ``done = gen >= maxGen`` after ``gen = gen + 1``, so a run of
  ``maxGen`` = 200 makes the initial population and 199 generations, gen = 1 ... 199 (pymoo's
  ``("n_gen", 200)`` makes the same: its iteration 1 is the initial population).
* **selection** (``normGeomSelect``, q = 0.08): the individual of rank r (1 = best, ties ranked
  after the later index) is drawn with probability q' (1 - q)^(r - 1), q' = q / (1 - (1 - q)^P);
  P sorted uniform numbers are walked along the cumulative sum in the population's index order,
  so the new population lists its copies by their old index.
* **crossovers** (``xOverOps`` = [2 0; 2 3; 2 0]): ``arithXover`` 2 times (c1 = a p1 + (1 - a) p2,
  c2 = (1 - a) p1 + a p2, one a ~ U[0, 1]); ``heuristicXover`` 2 times with 3 retries (below);
  ``simpleXover`` 2 times (one cut after gene ``round(rand*(numVar-2))+1``, the tails swapped).
* **mutations** (``mutOps`` = [4 0 0; 6 maxGen 3; 4 maxGen 3; 4 0 0]): ``boundaryMutation`` 4 times
  (one gene, drawn as the parents are, to its lower or upper bound with probability 1/2 each);
  ``multiNonUnifMutation`` 6 times (every gene, each towards its upper or lower bound with
  probability 1/2, by ``delta``); ``nonUnifMutation`` 4 times (one gene, by ``delta``);
  ``unifMutation`` 4 times (one gene, uniform in its bounds).
* ``delta(gen, maxGen, y, b)`` = y (rand (1 - r))^b with r = gen / maxGen (0.99 when above 1) and
  b = 3, y the distance to the bound the gene moves towards: the step shrinks to zero as gen
  approaches maxGen, and GAOT's last generation (gen = 199 of 200) still moves, by at most
  (1/200)^3 of y.
* **heuristicXover**: bt the better parent, wt the worse (the first parent only when strictly
  better: on a tie the second is ``bt``); c1 = bt + a (bt - wt), a ~ U[0, 1], drawn again while c1
  leaves the bounds, at most ``retry`` times; if none lands inside, c1 = wt; c2 = bt always.
* **evaluation** (``ga.m``, "make sure we created a new solution before evaluating"): a child equal
  to one of its parents takes that parent's fitness; any other child is evaluated.

Deviations from GAOT, each deliberate (``docs/energy-and-optimisation.md`` lists them):

* GAOT evaluates a new child the moment it is made. Here a child is evaluated when its fitness is
  first read: by a heuristic crossover that takes it as a parent, or, with every other new child of
  the generation, in one batch before the next selection. f is a function of the genes alone, so
  every fitness GAOT reads is the same and the search is GAOT's; only the evaluations of children
  that a later operator of the same generation overwrote before anything read them are saved.
  ``operator_counts()`` reports both: the evaluations GAOT would have made and those made.
* GAOT minimises nothing: it maximises its evaluation function. This algorithm minimises F, so
  "better" is "smaller" throughout, ties resolved as GAOT resolves them on -F.
* The random numbers are numpy's, drawn per operator for all its applications at once; GAOT's
  draws come from MATLAB's ``rand`` one at a time. The distributions are GAOT's, the streams not.
* ``normGeomSelect``'s walk would index past the population if the largest sorted draw exceeded
  the cumulative sum's last value (1 up to round-off; MATLAB stops with an error); here it picks
  the last individual.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pymoo.core.algorithm import Algorithm
from pymoo.core.population import Population

CROSSOVERS = (("arithmetic", 2), ("heuristic", 2), ("simple", 2))
MUTATIONS = (("boundary", 4), ("multi_nonuniform", 6), ("nonuniform", 4), ("uniform", 4))
OPERATORS = tuple(name for name, _ in CROSSOVERS + MUTATIONS)
GAOT_NAMES = {
    "arithmetic": "arithXover",
    "heuristic": "heuristicXover",
    "simple": "simpleXover",
    "boundary": "boundaryMutation",
    "multi_nonuniform": "multiNonUnifMutation",
    "nonuniform": "nonUnifMutation",
    "uniform": "unifMutation",
}
SHORT_NAMES = {
    "arithmetic": "arith",
    "heuristic": "heur",
    "simple": "simple",
    "boundary": "bound",
    "multi_nonuniform": "multinonunif",
    "nonuniform": "nonunif",
    "uniform": "unif",
}
HEURISTIC_RETRIES = 3  # xOverOps(2, 2)
SHAPE = 3.0  # b of the non-uniform mutations, mutOps(2:3, 3)
Q = 0.08  # normGeomSelect's probability of selecting the best
SEEDINGS = ("uniform", "initial")  # GAOT's initializega; or the initial trajectory as individual 0


def gaot_index(u, count: int) -> np.ndarray:
    """GAOT's ``round(rand*(count-1)+1)``, 0-based: uniform draws ``u`` in [0, 1) to indices
    0 .. count - 1, the first and last with half the weight of the others (MATLAB rounds half
    away from zero)."""
    return np.floor(np.asarray(u) * (count - 1) + 0.5).astype(int)


def delta(gen: int, max_gen: int, y, u, b: float = SHAPE):
    """GAOT's ``delta.m``: the non-uniform step y (u (1 - r))^b, r = gen / max_gen (0.99 when
    above 1), for the distances ``y`` to the bound and uniform draws ``u`` (arrays broadcast)."""
    r = gen / max_gen
    if r > 1:
        r = 0.99
    return np.asarray(y) * (np.asarray(u) * (1.0 - r)) ** b


def selection_probabilities(F, q: float = Q) -> np.ndarray:
    """``normGeomSelect``'s probability of each individual (F minimised: GAOT ranks -F in
    ascending order, stably, and gives rank 1 to the last, so among equal F the later index
    ranks better). Shape (P,), in the population's order, summing to 1."""
    F = np.asarray(F, dtype=float)
    P = len(F)
    order = np.argsort(-F, kind="stable")  # ascending in GAOT's fitness -F: the worst first
    rank = np.empty(P, dtype=int)
    rank[order] = np.arange(P, 0, -1)
    return q / (1.0 - (1.0 - q) ** P) * (1.0 - q) ** (rank - 1)


def normalised_geometric_selection(F, q: float, rng) -> np.ndarray:
    """Indices of the new population by ``normGeomSelect`` (P of them, P = len(F), in ascending
    order, as GAOT lists its copies): sorted uniform draws located in the cumulative sum of
    :func:`selection_probabilities`."""
    cumulative = np.cumsum(selection_probabilities(F, q))
    draws = np.sort(rng.random(len(F)))
    return np.minimum(np.searchsorted(cumulative, draws, side="right"), len(F) - 1)


# Operators: each over k applications at once, parents (k, n) -> children (k, n), the bounds
# xl, xu (n,); rng draws every application's numbers in one call per kind of number.


def arithmetic_crossover(p1, p2, rng, **_):
    """``arithXover``: c1 = a p1 + (1 - a) p2, c2 = (1 - a) p1 + a p2, one a ~ U[0, 1] per pair."""
    a = rng.random((len(p1), 1))
    return p1 * a + p2 * (1 - a), p1 * (1 - a) + p2 * a


def heuristic_crossover(p1, p2, rng, f1, f2, xl, xu, retries: int = HEURISTIC_RETRIES, **_):
    """``heuristicXover``: c1 = bt + a (bt - wt), a ~ U[0, 1], drawn up to ``retries`` times until
    c1 lies within [xl, xu]; the worse parent if none does; c2 = bt. bt is the first parent where
    its F ``f1`` is strictly below ``f2`` (GAOT: strictly larger fitness), else the second."""
    first_better = (np.asarray(f1) < np.asarray(f2))[:, None]
    bt, wt = np.where(first_better, p1, p2), np.where(first_better, p2, p1)
    a = rng.random((len(p1), retries))
    tries = bt[:, None, :] + a[:, :, None] * (bt - wt)[:, None, :]  # (k, retries, n)
    inside = np.all((tries >= xl) & (tries <= xu), axis=2)
    good = inside.any(axis=1)
    first = np.argmax(inside, axis=1)
    c1 = np.where(good[:, None], tries[np.arange(len(p1)), first], wt)
    return c1, bt.copy()


def simple_crossover(p1, p2, rng, **_):
    """``simpleXover``: one cut after gene ``round(rand*(n-2))+1`` (1-based), the tails swapped."""
    n = p1.shape[1]
    cut = gaot_index(rng.random(len(p1)), n - 1) + 1 if n > 1 else np.zeros(len(p1), dtype=int)
    head = np.arange(n)[None, :] < cut[:, None]
    return np.where(head, p1, p2), np.where(head, p2, p1)


def _one_gene(x, rng):
    rows = np.arange(len(x))
    return rows, gaot_index(rng.random(len(x)), x.shape[1])


def boundary_mutation(x, xl, xu, rng, **_):
    """``boundaryMutation``: one gene to its lower bound (draw < 1/2) or its upper bound."""
    x = x.copy()
    rows, gene = _one_gene(x, rng)
    x[rows, gene] = np.where(rng.random(len(x)) < 0.5, xl[gene], xu[gene])
    return x


def uniform_mutation(x, xl, xu, rng, **_):
    """``unifMutation``: one gene uniform in its bounds."""
    x = x.copy()
    rows, gene = _one_gene(x, rng)
    x[rows, gene] = xl[gene] + rng.random(len(x)) * (xu[gene] - xl[gene])
    return x


def _towards_bound(x, xl, xu, up, u, gen, max_gen, b):
    return np.where(up, x + delta(gen, max_gen, xu - x, u, b), x - delta(gen, max_gen, x - xl, u, b))


def nonuniform_mutation(x, xl, xu, rng, gen, max_gen, b=SHAPE, **_):
    """``nonUnifMutation``: one gene towards its upper bound (``round(rand)`` = 1, a draw >= 1/2)
    or its lower bound, by ``delta(gen, max_gen, distance, b)``."""
    x = x.copy()
    rows, gene = _one_gene(x, rng)
    up, u = rng.random(len(x)) >= 0.5, rng.random(len(x))
    x[rows, gene] = _towards_bound(x[rows, gene], xl[gene], xu[gene], up, u, gen, max_gen, b)
    return x


def multi_nonuniform_mutation(x, xl, xu, rng, gen, max_gen, b=SHAPE, **_):
    """``multiNonUnifMutation``: every gene, each towards its upper or lower bound (probability
    1/2 each) by its own ``delta(gen, max_gen, distance, b)``."""
    up, u = rng.random(x.shape) >= 0.5, rng.random(x.shape)
    return _towards_bound(x, xl, xu, up, u, gen, max_gen, b)


CROSSOVER_FUNCTIONS: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "arithmetic": arithmetic_crossover,
    "heuristic": heuristic_crossover,
    "simple": simple_crossover,
}
MUTATION_FUNCTIONS: dict[str, Callable[..., np.ndarray]] = {
    "boundary": boundary_mutation,
    "multi_nonuniform": multi_nonuniform_mutation,
    "nonuniform": nonuniform_mutation,
    "uniform": uniform_mutation,
}


def rounds(slots) -> list[np.ndarray]:
    """The applications of one operator (rows of ``slots``: the population slots each touches)
    in rounds of applications that share no slot, each application after every earlier one it
    shares a slot with: applying the rounds in turn, each at once, is applying them one by one."""
    slots = np.asarray(slots).reshape(len(slots), -1)
    level = np.zeros(len(slots), dtype=int)
    last: dict[int, int] = {}
    for j, row in enumerate(slots):
        level[j] = max((last[s] + 1 for s in row if s in last), default=0)
        for s in row:
            last[s] = level[j]
    return [np.flatnonzero(level == k) for k in range(level.max() + 1)] if len(slots) else []


def _number(F):
    """F as evaluated, NaN (no number: the worst) as +inf, so that NaN means "not evaluated"."""
    return np.where(np.isnan(F), np.inf, F)


def _inherited(child, p1, p2, f1, f2):
    """GAOT's test before evaluating a crossover's child: equal to the first parent, it takes its
    F; else equal to the second, its F; else it is new (F unknown, NaN). Returns (F, new)."""
    same1, same2 = np.all(child == p1, axis=1), np.all(child == p2, axis=1)
    return np.where(same1, f1, np.where(same2, f2, np.nan)), ~(same1 | same2)


def elitism(X, F, best_x, best_f) -> int:
    """GAOT's elitist step (``[bval,bindx] = min(...); startPop(bindx,:) = best``): the individual
    kept aside before selection replaces the population's worst (the first of equal worst), in
    place. Returns the slot replaced."""
    worst = int(np.argmax(F))
    X[worst], F[worst] = best_x, best_f
    return worst


class GaotGA(Algorithm):
    """GAOT's float GA (``ga.m`` with its defaults) as a pymoo algorithm that minimises F.

    Arguments: ``pop_size`` P; ``n_gen`` GAOT's maxGen (termOps, also the non-uniform mutations'
    maxGen; the run's termination should be ``("n_gen", n_gen)``); ``q`` of normGeomSelect;
    ``crossovers`` and ``mutations``, (name, applications per generation) in GAOT's order;
    ``shape`` b; ``seeding`` "uniform" (GAOT) or "initial" (``initial``, the genes (n,), as
    individual 0, clipped to the bounds). After a run: ``X`` (P, n) and ``F`` (P,) the last
    population, ``best_x``, ``best_f`` its best (the best of every population, by elitism),
    ``generation`` GAOT's gen of the last generation made, :meth:`operator_counts`.
    """

    def __init__(
        self,
        pop_size: int = 200,
        n_gen: int = 200,
        q: float = Q,
        crossovers=CROSSOVERS,
        mutations=MUTATIONS,
        shape: float = SHAPE,
        initial=None,
        seeding: str = "uniform",
        **kwargs,
    ):
        super().__init__(**kwargs)
        if seeding not in SEEDINGS:
            raise ValueError(f"seeding must be one of {SEEDINGS}, got {seeding!r}")
        if seeding == "initial" and initial is None:
            raise ValueError("seeding='initial' needs the initial genes")
        # not self.n_gen: pymoo's Algorithm.n_gen is a property that reads and writes n_iter
        self.pop_size, self.max_gen, self.q = int(pop_size), int(n_gen), float(q)
        self.crossovers, self.mutations, self.shape = tuple(crossovers), tuple(mutations), float(shape)
        self.seeding = seeding
        self.initial = None if initial is None else np.asarray(initial, dtype=float)
        # the population and its best, empty until the run makes them
        self.X, self.F, self.best_x = np.empty((0, 0)), np.empty(0), np.empty(0)
        self.best_f, self.generation = np.inf, 0
        self.counts = {
            name: {"applied": 0, "changed_applications": 0, "changed_individuals": 0}
            for name, _ in self.crossovers + self.mutations
        }
        self.gaot_evaluations = 0

    # ---- pymoo's frame --------------------------------------------------------------------

    def _initialize_infill(self):
        xl, xu = self.problem.xl, self.problem.xu
        X = xl + self.random_state.random((self.pop_size, self.problem.n_var)) * (xu - xl)
        if self.initial is not None and self.seeding == "initial":  # __init__ refuses "initial" without it
            X[0] = np.clip(self.initial, xl, xu)
        self.gaot_evaluations += self.pop_size
        return Population.new(X=X)

    def _initialize_advance(self, infills=None, **kwargs):
        self.X, self.F = infills.get("X").copy(), _number(infills.get("F")[:, 0])
        self._keep_best()

    def _infill(self):
        self.generation = self.n_iter - 1  # pymoo's iteration 1 is the initial population: gen = 1, 2, ...
        self._generation()
        pending = np.flatnonzero(np.isnan(self.F))
        self._pending = pending
        return Population.new(X=self.X[pending]) if len(pending) else None

    def _advance(self, infills=None, **kwargs):
        if infills is not None:
            self.F[self._pending] = _number(infills.get("F")[:, 0])
        elitism(self.X, self.F, self._kept_x, self._kept_f)
        self._keep_best()

    def _set_optimum(self):
        self.opt = Population.new(X=self.best_x[None], F=np.array([[self.best_f]]))

    def _finalize(self):
        self.pop = Population.new(X=self.X, F=self.F[:, None])

    # ---- GAOT's generation ---------------------------------------------------------------

    def _keep_best(self):
        i = int(np.argmin(self.F))  # GAOT's max of its fitness: the first of equal best
        self.best_x, self.best_f = self.X[i].copy(), float(self.F[i])

    def _evaluate(self, rows):
        """F of ``rows`` of the population where it is not known yet (NaN), by the evaluator."""
        rows = np.unique(rows)
        rows = rows[np.isnan(self.F[rows])]
        if len(rows):
            pop = self.evaluator.eval(self.problem, Population.new(X=self.X[rows]), algorithm=self)
            self.F[rows] = _number(pop.get("F")[:, 0])

    def _count(self, name, changed):
        """``changed`` (k, c) bool: which of each application's c children are new individuals."""
        entry = self.counts[name]
        entry["applied"] += len(changed)
        entry["changed_applications"] += int(np.sum(changed.any(axis=1)))
        entry["changed_individuals"] += int(changed.sum())
        self.gaot_evaluations += int(changed.sum())

    def _generation(self):
        rng, xl, xu, P = self.random_state, self.problem.xl, self.problem.xu, self.pop_size
        best = int(np.argmin(self.F))
        self._kept_x, self._kept_f = self.X[best].copy(), float(self.F[best])
        chosen = normalised_geometric_selection(self.F, self.q, rng)
        X, F = self.X[chosen], self.F[chosen]
        self.X, self.F = X, F
        for name, times in self.crossovers:
            pairs = gaot_index(rng.random((times, 2)), P)
            for batch in rounds(pairs):
                a, b = pairs[batch, 0], pairs[batch, 1]
                if name == "heuristic":
                    self._evaluate(np.concatenate([a, b]))
                p1, p2, f1, f2 = X[a], X[b], F[a], F[b]
                c1, c2 = CROSSOVER_FUNCTIONS[name](p1, p2, rng, f1=f1, f2=f2, xl=xl, xu=xu)
                g1, new1 = _inherited(c1, p1, p2, f1, f2)
                g2, new2 = _inherited(c2, p1, p2, f1, f2)
                X[a], F[a] = c1, g1
                X[b], F[b] = c2, g2  # GAOT writes c1 then c2: with a == b, c2 stays
                self._count(name, np.column_stack([new1, new2]))
        for name, times in self.mutations:
            slots = gaot_index(rng.random(times), P)
            for batch in rounds(slots):
                rows = slots[batch]
                children = MUTATION_FUNCTIONS[name](
                    X[rows], xl, xu, rng, gen=self.generation, max_gen=self.max_gen, b=self.shape
                )
                changed = ~np.all(children == X[rows], axis=1)
                X[rows], F[rows] = children, np.where(changed, np.nan, F[rows])
                self._count(name, changed[:, None])

    def operator_counts(self) -> dict:
        """Per operator (GAOT's name): applications, applications that made at least one new
        individual, new individuals made; and the evaluations GAOT's ``ga.m`` would have made
        (the initial population and every new child) beside those made (the evaluator's)."""
        return {
            "operators": {GAOT_NAMES[name]: dict(entry) for name, entry in self.counts.items()},
            "gaot_evaluations": self.gaot_evaluations,
            "evaluations_made": int(self.evaluator.n_eval),
            "generations": int(self.generation),
        }

    def progress_counts(self) -> str:
        """The operator counts in one short phrase: changed applications / applications."""
        return ", ".join(
            f"{SHORT_NAMES[name]} {entry['changed_applications']}/{entry['applied']}"
            for name, entry in self.counts.items()
        )

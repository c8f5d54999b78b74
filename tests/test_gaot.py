"""GAOT's GA (optimize.gaot) against what GAOT's own MATLAB source does: each operator on inputs
whose result is known from that source's formulas, and the algorithm's schedule, elitism and
evaluations on small problems."""

import numpy as np
import pytest
from pymoo.core.callback import Callback
from pymoo.core.problem import Problem
from pymoo.optimize import minimize

from optimize import gaot


class Draws:
    """A stand-in generator: each ``random(shape)`` returns the next of ``values``, broadcast to
    the shape asked for."""

    def __init__(self, *values):
        self.values = list(values)

    def random(self, shape=None):
        value = np.asarray(self.values.pop(0), dtype=float)
        return value if shape is None else np.broadcast_to(value, shape).copy()


class Sphere(Problem):
    """sum (x - 0.3)^2 over [0, 1]^n, evaluated in batches."""

    def __init__(self, n_var=4):
        super().__init__(n_var=n_var, n_obj=1, xl=np.zeros(n_var), xu=np.ones(n_var))

    def _evaluate(self, x, out, *args, **kwargs):
        out["F"] = np.sum((x - 0.3) ** 2, axis=1)[:, None]


def run(algorithm, generations, seed=1, problem=None, callback=None):
    extra = {} if callback is None else {"callback": callback}
    return minimize(problem or Sphere(), algorithm, ("n_gen", generations), seed=seed, verbose=False, **extra).algorithm


class Generations(Callback):
    """Counts pymoo's iterations: after the k-th, GAOT's next generation is gen = k."""

    def __init__(self):
        super().__init__()
        self.gen, self.F = 1, []

    def notify(self, algorithm):
        self.F.append(algorithm.F.copy())
        self.gen = algorithm.n_iter  # the generation made next is gen = n_iter (pymoo adds 1 after this)


# ---- the schedule of the non-uniform mutations (GAOT's delta) -------------------------------


def test_non_uniform_mutation_moves_one_gene_by_gaots_delta():
    # nonUnifMutation: gene round(rand*(n-1))+1, towards the upper bound when round(rand) = 1, by
    # delta = y (rand (1 - gen/maxGen))^3, y the distance to that bound
    xl, xu = np.zeros(5), np.full(5, 2.0)
    x = np.array([[0.5, 1.0, 1.5, 0.2, 1.9]])
    for gen, max_gen in ((1, 200), (100, 200), (199, 200), (250, 200)):
        r = gen / max_gen if gen <= max_gen else 0.99
        up = gaot.nonuniform_mutation(x, xl, xu, Draws(0.5, 0.7, 0.6), gen=gen, max_gen=max_gen)  # gene 2, up
        down = gaot.nonuniform_mutation(x, xl, xu, Draws(0.5, 0.2, 0.6), gen=gen, max_gen=max_gen)
        expected_up, expected_down = x.copy(), x.copy()
        expected_up[0, 2] = 1.5 + (2.0 - 1.5) * (0.6 * (1 - r)) ** 3
        expected_down[0, 2] = 1.5 - 1.5 * (0.6 * (1 - r)) ** 3
        np.testing.assert_allclose(up, expected_up, rtol=0, atol=1e-15)
        np.testing.assert_allclose(down, expected_down, rtol=0, atol=1e-15)


def test_multi_non_uniform_mutation_moves_every_gene_by_its_own_delta():
    xl, xu = np.zeros(4), np.ones(4)
    x = np.array([[0.2, 0.4, 0.6, 0.8]])
    direction, u = np.array([[0.9, 0.1, 0.5, 0.49]]), np.array([[0.3, 0.6, 0.9, 1.0]])
    child = gaot.multi_nonuniform_mutation(x, xl, xu, Draws(direction, u), gen=50, max_gen=200)
    step = (u * 0.75) ** 3
    expected = np.where(direction >= 0.5, x + (1 - x) * step, x - x * step)
    np.testing.assert_allclose(child, expected, rtol=0, atol=1e-15)
    assert np.all(child != x)


@pytest.mark.parametrize("mutation", ["nonuniform", "multi_nonuniform"])
def test_the_non_uniform_steps_shrink_with_the_generation_of_the_run(mutation, monkeypatch):
    # In a run of maxGen = 12 generations (gen = 1 ... 11), every step of a non-uniform mutation is
    # y (u (1 - gen/12))^3 with u uniform: no larger than (1 - gen/12)^3 of the distance to its
    # bound, and the largest of each generation's many steps close to it. This fails if the
    # schedule is dead (pymoo's n_gen alias: every step 0) or uses (gen + 1)/maxGen (the last
    # generation would not move).
    G, steps = 12, []
    counter = Generations()
    real = gaot.MUTATION_FUNCTIONS[mutation]

    def recorded(x, xl, xu, rng, **kwargs):
        child = real(x, xl, xu, rng, **kwargs)
        y = np.where(child > x, xu - x, x - xl)
        moved = child != x
        steps.append((counter.gen, np.abs(child - x)[moved] / y[moved], np.sum(np.any(moved, axis=1)), len(x)))
        return child

    monkeypatch.setitem(gaot.MUTATION_FUNCTIONS, mutation, recorded)
    algorithm = gaot.GaotGA(pop_size=30, n_gen=G, crossovers=(), mutations=((mutation, 40),))
    run(algorithm, G, callback=counter)
    assert sorted({gen for gen, *_ in steps}) == list(range(1, G))
    for gen in range(1, G):
        factors = np.concatenate([f for g, f, *_ in steps if g == gen])
        bound = (1 - gen / G) ** 3
        assert np.all(factors <= bound * (1 + 1e-9)), gen
        assert factors.max() >= 0.5 * bound, gen
        assert sum(m for g, _, m, _ in steps if g == gen) == sum(k for g, *_, k in steps if g == gen) == 40  # all moved


def test_pymoos_n_gen_alias_does_not_reach_the_schedule():
    # pymoo 0.6.2's Algorithm.n_gen reads and writes n_iter: the budget lives in max_gen
    algorithm = gaot.GaotGA(pop_size=10, n_gen=200)
    algorithm.n_iter = 5
    assert algorithm.max_gen == 200 and algorithm.n_gen == 5


# ---- selection, picks, crossovers, the other mutations -------------------------------------


def test_normalised_geometric_selection_probabilities_follow_gaots_ranking():
    # normGeomSelect ranks GAOT's fitness (-F) in ascending order, stably, rank 1 to the last:
    # among equal F the later index ranks better
    q, F = 0.08, np.array([3.0, 1.0, 2.0, 1.0])
    rank = np.array([4, 2, 3, 1])
    expected = q / (1 - (1 - q) ** 4) * (1 - q) ** (rank - 1)
    np.testing.assert_allclose(gaot.selection_probabilities(F, q), expected, rtol=1e-15)
    rng = np.random.default_rng(3)
    picks = np.concatenate([gaot.normalised_geometric_selection(F, q, rng) for _ in range(50_000)])
    np.testing.assert_allclose(np.bincount(picks, minlength=4) / len(picks), expected, atol=3e-3)
    one = gaot.normalised_geometric_selection(np.arange(10.0)[::-1], q, rng)
    assert np.all(np.diff(one) >= 0)  # copies listed by their old index, as GAOT's walk makes them


def test_parents_are_drawn_with_half_weight_at_the_ends():
    # round(rand*(P-1)+1): slots 1 and P have half the weight of the others
    index = gaot.gaot_index(np.random.default_rng(4).random(400_000), 5)
    np.testing.assert_allclose(
        np.bincount(index, minlength=5) / len(index), [1 / 8, 1 / 4, 1 / 4, 1 / 4, 1 / 8], atol=3e-3
    )
    assert gaot.gaot_index(np.array([0.0, 0.125 - 1e-12, 0.125, 0.9999]), 5).tolist() == [0, 0, 1, 4]


def test_heuristic_crossover_retries_then_gives_the_worse_parent():
    # heuristicXover: c1 = bt + a (bt - wt), drawn again (at most 3 times) while it leaves the
    # bounds, else wt; c2 = bt. Here bt = [0.9, 0.5], wt = [0.1, 0.5]: inside only for a <= 0.125
    xl, xu = np.zeros(2), np.ones(2)
    bt, wt = np.array([[0.9, 0.5]]), np.array([[0.1, 0.5]])
    for p1, p2, f1, f2 in ((bt, wt, [0.2], [0.7]), (wt, bt, [0.7], [0.2])):
        c1, c2 = gaot.heuristic_crossover(p1, p2, Draws([[1.0, 0.5, 0.2]]), f1=f1, f2=f2, xl=xl, xu=xu)
        assert np.array_equal(c1, wt) and np.array_equal(c2, bt)  # no retry landed inside
        c1, c2 = gaot.heuristic_crossover(p1, p2, Draws([[0.5, 0.1, 0.05]]), f1=f1, f2=f2, xl=xl, xu=xu)
        np.testing.assert_allclose(c1, [[0.9 + 0.1 * 0.8, 0.5]], rtol=1e-15)  # the first draw inside: the second
        assert np.array_equal(c2, bt)
    # on a tie GAOT takes the second parent as the better
    c1, c2 = gaot.heuristic_crossover(bt, wt, Draws([[0.05, 0.05, 0.05]]), f1=[0.5], f2=[0.5], xl=xl, xu=xu)
    assert np.array_equal(c2, wt) and np.array_equal(c1, wt + 0.05 * (wt - bt))


def test_the_heuristic_crossover_reads_the_fitness_of_children_made_before_it(monkeypatch):
    # GAOT evaluates every child at once, so a heuristic crossover that picks a child of this
    # generation's arithmetic crossover compares its true fitness: never an unknown one
    seen, real = [], gaot.heuristic_crossover
    problem = Sphere()

    def recorded(p1, p2, rng, f1, f2, **kwargs):
        seen.append((p1, p2, np.asarray(f1), np.asarray(f2)))
        return real(p1, p2, rng, f1=f1, f2=f2, **kwargs)

    monkeypatch.setitem(gaot.CROSSOVER_FUNCTIONS, "heuristic", recorded)
    # 3 individuals and 20 arithmetic crossovers a generation: the heuristic's parents are children
    run(gaot.GaotGA(pop_size=3, n_gen=15, crossovers=(("arithmetic", 20), ("heuristic", 2)), mutations=()), 15)
    assert len(seen) >= 14 * 2 / 2
    for p1, p2, f1, f2 in seen:
        np.testing.assert_array_equal(f1, problem.evaluate(p1)[:, 0])
        np.testing.assert_array_equal(f2, problem.evaluate(p2)[:, 0])


def test_arithmetic_and_simple_crossovers_and_the_one_gene_mutations():
    xl, xu = np.zeros(4), np.ones(4)
    p1, p2 = np.array([[0.1, 0.2, 0.3, 0.4]]), np.array([[0.9, 0.8, 0.7, 0.6]])
    c1, c2 = gaot.arithmetic_crossover(p1, p2, Draws([[0.25]]))
    np.testing.assert_allclose(c1, 0.25 * p1 + 0.75 * p2) and np.testing.assert_allclose(c2, 0.75 * p1 + 0.25 * p2)
    c1, c2 = gaot.simple_crossover(p1, p2, Draws(0.5))  # cut after gene round(0.5 * 2) + 1 = 2
    assert c1.tolist() == [[0.1, 0.2, 0.7, 0.6]] and c2.tolist() == [[0.9, 0.8, 0.3, 0.4]]
    assert gaot.boundary_mutation(p1, xl, xu, Draws(0.0, 0.3)).tolist() == [[0.0, 0.2, 0.3, 0.4]]
    assert gaot.boundary_mutation(p1, xl, xu, Draws(1.0 - 1e-12, 0.5)).tolist() == [[0.1, 0.2, 0.3, 1.0]]
    np.testing.assert_allclose(gaot.uniform_mutation(p1, xl, xu, Draws(0.5, 0.77)), [[0.1, 0.2, 0.77, 0.4]])


def test_rounds_apply_each_application_after_those_it_shares_a_slot_with():
    assert [r.tolist() for r in gaot.rounds([3, 1, 3, 3, 2])] == [[0, 1, 4], [2], [3]]
    assert [r.tolist() for r in gaot.rounds([[0, 1], [2, 3], [1, 2], [4, 4]])] == [[0, 1, 3], [2]]


# ---- elitism, termination, evaluations -----------------------------------------------------


def test_elitism_copies_the_old_best_over_the_new_worst_even_when_the_best_survived():
    X, F = np.arange(8.0).reshape(4, 2), np.array([0.5, 2.0, 0.1, 2.0])
    assert gaot.elitism(X, F, np.array([4.0, 5.0]), 0.1) == 1  # the first of the equal worst
    assert X.tolist() == [[0, 1], [4, 5], [4, 5], [6, 7]] and F.tolist() == [0.5, 0.1, 0.1, 2.0]


def test_every_generation_the_best_before_selection_replaces_the_worst(monkeypatch):
    calls, real = [], gaot.elitism
    counter = Generations()

    def recorded(X, F, best_x, best_f):
        calls.append((F.copy(), best_f, best_x.copy()))
        return real(X, F, best_x, best_f)

    monkeypatch.setattr(gaot, "elitism", recorded)
    G = 25
    run(gaot.GaotGA(pop_size=8, n_gen=G), G, callback=counter)
    assert len(calls) == G - 1  # maxGenTerm: gen = 1 ... maxGen - 1
    for (_F_new, best_f, _), F_before in zip(calls, counter.F, strict=False):
        assert best_f == F_before.min()  # the best of the population the generation started from
    # GAOT's copy is unconditional: it also happens when the new population holds as good a one
    assert any(F_new.min() <= best_f for F_new, best_f, _ in calls)
    assert all(F.min() <= before.min() for F, before in zip(counter.F[1:], counter.F, strict=False))


def test_the_run_keeps_true_fitnesses_and_counts_gaots_evaluations():
    problem = Sphere(6)
    G, P = 30, 20
    algorithm = run(gaot.GaotGA(pop_size=P, n_gen=G), G, problem=problem)
    np.testing.assert_array_equal(algorithm.F, problem.evaluate(algorithm.X)[:, 0])  # every carried F is f(x)
    assert algorithm.best_f == algorithm.F.min() and algorithm.generation == G - 1
    counts = algorithm.operator_counts()
    for name, times in gaot.CROSSOVERS + gaot.MUTATIONS:
        entry = counts["operators"][gaot.GAOT_NAMES[name]]
        assert entry["applied"] == times * (G - 1)
        assert entry["changed_applications"] <= entry["applied"]
        assert entry["changed_individuals"] <= (2 if name in dict(gaot.CROSSOVERS) else 1) * entry["applied"]
    new = sum(e["changed_individuals"] for e in counts["operators"].values())
    assert counts["gaot_evaluations"] == P + new >= counts["evaluations_made"] == algorithm.evaluator.n_eval


def test_seeding_initial_puts_the_initial_genes_in_and_uniform_does_not():
    initial = np.full(4, 0.3)
    seeded = minimize(
        Sphere(), gaot.GaotGA(pop_size=10, n_gen=1, initial=initial, seeding="initial"), ("n_gen", 1), seed=2
    ).algorithm
    uniform = minimize(Sphere(), gaot.GaotGA(pop_size=10, n_gen=1, initial=initial), ("n_gen", 1), seed=2).algorithm
    assert np.array_equal(seeded.X[0], initial) and seeded.best_f == 0.0
    assert not np.any(np.all(uniform.X == initial, axis=1)) and uniform.best_f > 0
    with pytest.raises(ValueError, match="seeding"):
        gaot.GaotGA(seeding="best")


def test_the_ga_seeding_option_names_its_results_and_is_refused_without_a_ga(capsys, tmp_path):
    from cli_run import one_line_error
    from cli_run import run as run_cli

    one_line_error(
        capsys,
        "optimize",
        "--case",
        "1",
        "--method",
        "slsqp",
        "--ga-seeding",
        "initial",
        "--out",
        tmp_path,
        match="--method slsqp runs no GA",
    )
    code, _, err = run_cli(
        capsys,
        "optimize",
        "--case",
        "1",
        "--method",
        "ga",
        "--budget",
        "400",
        "--ga-seeding",
        "initial",
        "--out",
        tmp_path,
    )
    assert code == 0 and (tmp_path / "case1_ga_budget400_gaseedinitial_seed0.json").exists()
    assert "changed/applied: arith " in err and " multinonunif " in err  # the progress line counts the operators

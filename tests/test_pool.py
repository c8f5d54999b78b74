"""The pool of ``capaman reproduce`` (``capaman.pool.Ahead``): the longest waiting job first, a job
asked for twice made once, each group of jobs taken up once all of it has ended; and what the main
job gives it (``capaman.run.ReproduceRun.submit_jobs``)."""

import time

import pytest

from capaman.pool import Ahead


def test_a_free_worker_takes_the_waiting_job_of_highest_priority():
    ahead = Ahead(2)
    given = []
    submit = ahead.pool.submit
    ahead.pool.submit = lambda function, *args: given.append(args[0]) or submit(function, *args)
    try:
        ahead.call("first", time.sleep, 0.5, priority=0.0)  # both workers busy from here on
        ahead.call("second", time.sleep, 0.5, priority=0.0)
        for seconds, priority in ((0.01, 1.0), (0.02, 5.0), (0.03, 3.0), (0.04, 5.0)):
            ahead.call(seconds, time.sleep, seconds, priority=priority)
        assert given == [0.5, 0.5]  # the rest wait for a free worker
        for key in (0.01, 0.02, 0.03, 0.04):
            ahead.result(key)
    finally:
        ahead.close()
    assert given == [0.5, 0.5, 0.02, 0.04, 0.03, 0.01]  # by priority, ties in the order given


def test_a_key_given_twice_is_one_job_and_its_result_can_be_asked_for_again():
    calls = []

    def job(value):
        calls.append(value)
        return value

    ahead = Ahead(1)  # no pool: jobs run here when asked for
    ahead.call("a", job, 1)
    ahead.call("a", job, 2)
    assert ahead.result("a") == 1 and ahead.result("a") == 1 and calls == [1]


def test_a_group_is_taken_up_once_all_its_jobs_have_ended_as_they_end():
    ahead = Ahead(2)
    try:
        ahead.call("slow", time.sleep, 1.5)
        ahead.call("fast", time.sleep, 0.01)
        groups = {"waits for slow": ["fast", "slow"], "fast alone": ["fast"]}
        order = []
        for name in ahead.ready(groups):
            order.append(name)
            assert all(ahead.done(key) for key in groups[name])
    finally:
        ahead.close()
    assert order == ["fast alone", "waits for slow"]  # not in the groups' own order


def test_a_failed_job_raises_where_its_result_is_asked_for():
    ahead = Ahead(2)
    try:
        ahead.call("bad", time.sleep, -1)
        with pytest.raises(ValueError):
            ahead.result("bad")
    finally:
        ahead.close(failed=True)


class Recorded:
    """A pool that only notes what it is given: {key: (priority, what it would run)}."""

    def __init__(self):
        self.given = {}

    def run(self, key, method, params, case, priority=0.0, **kwargs):
        self.given.setdefault(key, (priority, method, kwargs))

    def call(self, key, function, *args, priority=0.0):
        self.given.setdefault(key, (priority, function.__name__, args))


@pytest.mark.parametrize("calibration", ["nominal", "paper"])
def test_the_main_job_asks_for_each_run_once_and_its_cases_runs_first(tmp_path, calibration):
    from capaman.reproduce import QUICK
    from capaman.run import ReproduceRun
    from capaman_sim.cases import all_cases
    from capaman_sim.model import default_model_path

    pool = Recorded()
    cases = all_cases()
    run = ReproduceRun(tmp_path, QUICK, default_model_path(), calibration, cases, quick=True, pool=pool)
    groups = run.submit_jobs()
    table = [key for kind, _ in groups if kind == "table" for key in groups[(kind, _)]]
    unlimited = {run.made[case.key].keys["unlimited"] for case in cases}
    shared = unlimited & set(table)  # the case's SLSQP without the limits is the table's SLSQP
    # on the paper calibration, for the five cases with the paper's figures; on the nominal, none
    assert len(shared) == (5 if calibration == "paper" else 0)
    runs = [key for keys in groups.values() for key in keys if key[0] == "run"]
    assert len(pool.given) == len(set(runs)) + 3  # every run once, and three fronts
    ours = [pool.given[key][0] for case in cases for key in run.made[case.key].keys.values() if key not in shared]
    theirs = [pool.given[key][0] for key in table if key not in unlimited]
    assert min(ours) > max(theirs)  # a case's video and figures wait for its runs: they go first

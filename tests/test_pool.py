"""The pool of ``capaman reproduce`` (``capaman.pool.Ahead``): the longest waiting job first, a job
asked for twice made once, each group of jobs taken up once all of it has ended."""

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

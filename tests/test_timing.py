"""The shared timing helpers: what they call and what they return."""

import time

import jax.numpy as jnp
import pytest

from pbjax.timing import median_seconds, stopwatch, time_calls, timed, time_planner


def test_timed_returns_the_result_and_its_seconds():
    out, s = timed(lambda x, y=0: jnp.asarray(x + y), 2, y=3)
    assert int(out) == 5 and s >= 0.0
    _, slept = timed(time.sleep, 0.02)
    assert slept >= 0.02


def test_time_calls_warms_up_then_times_each_call():
    seen = []
    t = time_calls(lambda i: seen.append(i) or i, 3, index=True)
    assert seen == [3, 0, 1, 2]  # the warm-up gets an index no timed call uses
    assert len(t.wall) == len(t.cpu) == 3 and t.out == 2 and t.first >= 0.0
    assert t.min <= t.median and t.cpu_median >= 0.0
    cold = time_calls(lambda: 1, 2, warmup=False)
    assert cold.first != cold.first and cold.out == 1  # NaN: no warm-up call
    with pytest.raises(ValueError, match="repeats"):
        time_calls(lambda: 1, 0)
    assert median_seconds(lambda: time.sleep(0.01), 3) >= 0.01


def test_time_planner_and_stopwatch():
    class Sleeper:
        calls = 0

        def plan(self, key, problems):
            Sleeper.calls += 1
            time.sleep(0.01)
            return jnp.zeros(1)

    assert time_planner(Sleeper(), None, None, repeats=2) >= 0.01 and Sleeper.calls == 3
    with stopwatch() as sw:
        time.sleep(0.02)
        assert sw.seconds >= 0.02
    done = sw.seconds
    assert done >= 0.02 and sw.seconds == done  # frozen once the block ends

"""Per-problem timing of JAX planners (timing="per_problem") and tables that say which time they show."""

import numpy as np
import pandas as pd
import pytest

import pbjax.planners
from pbjax import make_problems
from pbjax.eval import benchmark, summary_table, to_markdown

S, EACH = 32, 5


def _serpentine(n):
    """Walls on every odd row, each with one gap near alternating ends (columns ``n - 2`` and
    1): the only way from the top-left corner to the bottom rows zigzags through every corridor."""
    occ = np.zeros((n, n), bool)
    for r in range(1, n - 1, 2):
        occ[r] = True
        occ[r, n - 2 if (r // 2) % 2 == 0 else 1] = False
    return occ


def _problems():
    """``EACH`` easy problems (goal two cells away on an open map), then ``EACH`` hard ones
    (start and goal at the two ends of the serpentine maze), on a table of the two maps."""
    maps = np.stack([np.zeros((S, S), bool), _serpentine(S)])
    start = np.zeros((2 * EACH, 2), np.int32)
    goal = np.array([[0, 2]] * EACH + [[S - 2, 0]] * EACH, np.int32)
    index = np.repeat([0, 1], EACH).astype(np.int32)
    return make_problems(maps, start, goal, map_index=index)


@pytest.fixture(scope="module")
def runs():
    """The same planner object benchmarked with both timings (its batch executable compiles once)."""
    planner = pbjax.planners.make("bug2")
    p = _problems()
    return benchmark({"bug2": planner}, p, key=0, timing="per_problem"), benchmark({"bug2": planner}, p, key=0)


def test_per_problem_time_follows_difficulty(runs):
    per, _ = runs
    easy, hard = per.iloc[:EACH], per.iloc[EACH:]
    assert per.success.all()
    # the hand-built difficulty: the easy path is 2 steps, the hard one crosses 15 corridors of 32 cells
    assert (easy.path_length == 2).all() and (hard.path_length > 15 * (S - 1)).all()
    assert set(per.time_kind) == {"per problem"}
    assert hard.time.median() > 3 * easy.time.median()
    # the batch figures stay the amortised call: one chunk, one value
    assert (per.amortised_time_s == per.batch_time_s / per.batch_size).all() and per.amortised_time_s.nunique() == 1


def test_batch_timing_keeps_the_amortised_figure(runs):
    per, batch = runs
    assert set(batch.time_kind) == {"batch/B"} and set(batch.memory_kind) == {"compiled/B"}
    assert np.allclose(batch.time, batch.amortised_time_s, rtol=1e-6, atol=0) and batch.amortised_time_s.nunique() == 1
    assert (batch.compile_s == 0).all() and (per.compile_s > 0).all()  # the batch executable was reused
    # per-problem timing changes the time columns only: the rows come from the batch call
    timing = ["time", "batch_time_s", "compile_s", "load_s", "amortised_time_s", "time_kind"]
    pd.testing.assert_frame_equal(per.drop(columns=timing), batch.drop(columns=timing))


def test_tables_say_which_time_they_show(runs):
    per, batch = runs
    t = summary_table(per, "II")
    assert "Time (s, per problem)" in t.columns and "Time (s)" not in t.columns
    assert "Time (s, batch/B)" in summary_table(batch, "II").columns
    both = pd.concat([per.assign(planner="bug2 alone"), batch], ignore_index=True)
    t = summary_table(both, "II")
    assert t.loc["bug2 alone", "Time (s, per problem)"] == pytest.approx(per.time.mean())
    assert np.isnan(t.loc["bug2 alone", "Time (s, batch/B)"]) and np.isnan(t.loc["bug2", "Time (s, per problem)"])
    md = to_markdown(t, digits=6).splitlines()
    head = [c.strip() for c in md[0].strip("|").split("|")]
    cells = {row.split("|")[1].strip(): [c.strip() for c in row.strip("|").split("|")] for row in md[2:]}
    alone, batched = head.index("Time (s, per problem)"), head.index("Time (s, batch/B)")
    assert "[" in cells["bug2 alone"][alone]  # the per-problem times vary: an interval
    assert "[" not in cells["bug2"][batched]  # one chunk: a single value, no interval

"""OMPL worker processes you can trust: they die with their parent, run from an unguarded
script, reproduce a seed under load, and report each solve's memory.

Oracles: the kernel's process table (``/proc``: which processes descend from a parent and
whether they are still alive), a script's exit status and stderr, the same seed run on an
idle and a loaded machine, ``continuous_path_is_legal`` for the paths, hand-computed bounds
for memory (a roadmap holds at least its states' bytes; the fallback estimate's formula).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

import pbjax
from pbjax.moves import continuous_path_is_legal
from pbjax.planners import make

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}


def _walled(h=32, w=32, b=1):
    occ = np.zeros((h, w), bool)
    occ[:, w // 2] = True
    return occ, pbjax.make_problems(np.broadcast_to(occ, (b, h, w)).copy(), np.tile([3, 3], (b, 1)), np.tile([h - 4, w - 3], (b, 1)))


# ------------------------------------------------------------------ process table helpers
def _ppids() -> dict:
    """``{pid: parent pid}`` of every live (non-zombie) process, from /proc."""
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                out[int(d)] = int(fields[1])
    return out


def _descendants(pid: int) -> set:
    ppid = _ppids()
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, q in ppid.items() if q in frontier} - found
        found |= frontier
    return found


def _alive(pids) -> set:
    live = _ppids()
    return {p for p in pids if p in live}


_LONG_PLAN = textwrap.dedent(
    """
    import numpy as np, jax, pbjax
    from pbjax.planners import make
    occ = np.zeros((64, 64), bool); occ[:, 32] = True  # unsolvable: only the clock ends it
    p = pbjax.make_problems(np.stack([occ] * 2), np.tile([5, 5], (2, 1)), np.tile([50, 50], (2, 1)))
    print("PLANNING", flush=True)
    make("rrt_connect", workers=2, time_limit=120.0, max_iterations=None, mode="full").plan(jax.random.key(0), p)
    print("FINISHED", flush=True)
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_their_parent_on_sigkill_sigterm_and_sigint():
    """Three parents plan a long OMPL batch on a 2-worker pool; one is SIGKILLed, one
    SIGTERMed, one SIGINTed (Ctrl-C: KeyboardInterrupt in ``plan``). Within a few seconds no
    process they started (workers, or a resource tracker) may be alive. (Before: after SIGKILL
    or SIGTERM the spawn workers and multiprocessing's resource tracker were re-parented to
    pid 1 and kept running.)"""
    # the parents start as a shell would start them: default SIGINT / SIGTERM actions and no
    # blocked signals, whatever this (xdist worker) process inherited or set up for itself
    inherited = {"SIGINT": signal.getsignal(signal.SIGINT), "SIGTERM": signal.getsignal(signal.SIGTERM),
                 "blocked": sorted(signal.pthread_sigmask(signal.SIG_BLOCK, []))}

    def default_signals():
        signal.pthread_sigmask(signal.SIG_SETMASK, [])
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_DFL)

    procs = {sig: subprocess.Popen([sys.executable, "-c", _LONG_PLAN], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                                   preexec_fn=default_signals)
             for sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)}
    try:
        for p in procs.values():
            assert p.stdout.readline().strip() == "PLANNING", p.stderr.read()
        kids = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(len(_descendants(p.pid)) < 2 for p in procs.values()):
            time.sleep(0.2)
        time.sleep(1.5)  # the workers are solving now
        for sig, p in procs.items():
            kids[sig] = _descendants(p.pid)
            assert len(kids[sig]) >= 2, kids
            assert p.poll() is None
        for sig, p in procs.items():
            os.kill(p.pid, sig)
        for sig, p in procs.items():
            try:  # (Python ends on an uncaught KeyboardInterrupt by SIGINT; 30 s: a loaded CI machine)
                code = p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                raise AssertionError(f"the {sig.name}ed parent did not end in 30 s; this process had {inherited}; "
                                     f"its stderr: {p.stderr.read()[-2000:]}") from None
            assert code == -sig, (sig.name, code, p.stderr.read()[-2000:])
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(k) for k in kids.values()):
            time.sleep(0.1)
        assert not {sig.name: _alive(k) for sig, k in kids.items() if _alive(k)}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()


def test_unguarded_script_plans_with_the_process_pool(tmp_path):
    """A plain script planning at top level, without ``if __name__ == "__main__":``, on a
    2-worker pool (before: every spawn worker re-ran the script, RuntimeError)."""
    script = tmp_path / "plan_unguarded.py"
    script.write_text(
        textwrap.dedent(
            """
            import json, numpy as np, jax, pbjax
            from pbjax.planners import make
            occ = np.zeros((24, 24), bool); occ[:, 12] = True; occ[2:5, 12] = False
            p = pbjax.make_problems(np.stack([occ] * 4), np.array([[3, 3], [20, 2], [12, 5], [6, 8]]), np.array([[20, 20], [3, 21], [12, 19], [18, 16]]))
            print("TOP LEVEL RAN", flush=True)
            res = make("rrt_connect", workers=2, chunk_size=1).plan(jax.random.key(0), p)
            print(json.dumps({"path": np.asarray(res.path).tolist(), "n": np.asarray(res.path_len).tolist(),
                              "exact": np.asarray(res.extras["exact"]).tolist()}))
            """
        )
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180, env=ENV, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "RuntimeError" not in out.stderr and "Error" not in out.stderr, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "TOP LEVEL RAN" and len(lines) == 2, out.stdout  # the script ran once, in the parent only
    r = json.loads(lines[1])
    occ = np.zeros((24, 24), bool)
    occ[:, 12] = True
    occ[2:5, 12] = False
    starts, goals = [[3, 3], [20, 2], [12, 5], [6, 8]], [[20, 20], [3, 21], [12, 19], [18, 16]]
    assert all(r["exact"])
    for i in range(4):
        assert continuous_path_is_legal(occ, np.asarray(r["path"][i]), r["n"][i], start=starts[i], goal=goals[i])


def test_worker_processes_do_not_import_jax():
    """A default-pool worker solves OMPL problems with numpy and OMPL only; the pbjax package
    namespace still works there when code asks for it."""
    from pbjax.planners._ompl_worker import solve_chunk
    from pbjax.planners._procpool import WorkerPool

    occ, p = _walled(b=1)
    arrays = [np.asarray(x) for x in (p.occupancy, p.start, p.goal, p.extent)] + [np.asarray([7], np.uint64)]
    pool = WorkerPool(1)
    try:
        t = time.perf_counter()
        out = pool.submit(solve_chunk, make("rrt_connect", max_iterations=500).spec, *arrays).result()
        first = time.perf_counter() - t
        assert out[0]["iterations"] > 500 and not out[0]["exact"]
        for name in ("rt_ompl", "sprm_ompl"):  # the Python planners' module loads without JAX too
            assert not pool.submit(solve_chunk, make(name, max_iterations=500).spec, *arrays).result()[0]["exact"]
        assert pool.submit(eval, "sorted(m for m in __import__('sys').modules if m.split('.')[0] in ('jax', 'flax'))").result() == []
        assert pool.submit(eval, "__import__('pbjax').make_problems.__name__").result() == "make_problems"
    finally:
        pool.shutdown()
    assert first < 30.0  # no JAX import in the worker's start (about 0.5 s idle; JAX adds 3+ s)


def test_pool_errors_are_clear():
    from pbjax.planners import ompl as O
    from pbjax.planners._procpool import BrokenWorkerPool, WorkerPool
    from pbjax.planners.registry import unregister

    pool = WorkerPool(1)
    try:
        with pytest.raises(ZeroDivisionError):
            pool.submit(eval, "1 / 0").result()
        assert pool.submit(eval, "6 * 7").result() == 42  # a task's exception leaves the worker serving
        with pytest.raises(BrokenWorkerPool, match="exited"):
            pool.submit(os._exit, 3).result()
        with pytest.raises(BrokenWorkerPool):
            pool.submit(eval, "1")
    finally:
        pool.shutdown()

    def local_planner(grid, start, goal, rng, stop, **kw):
        raise AssertionError("never runs")

    local_planner.__module__ = "__main__"  # as if defined in a user's script
    O.register_python_planner("_test_main_planner", local_planner, {}, "test")
    try:
        occ, p = _walled(b=2)
        with pytest.raises(ValueError, match="__main__.*workers=1"):
            make("_test_main_planner", workers=2).plan(jax.random.key(0), p)
    finally:
        unregister("_test_main_planner")
        O._PYTHON_PLANNERS.pop("_test_main_planner", None)


# ------------------------------------------------------------------ reproducible under load
def _burners(n):
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_default_budget_reproduces_a_seed_under_load():
    """RRT-Connect with its defaults on an unsolvable map: the iteration budget, not the
    clock, ends the solve, so a run on a loaded machine (CPU burners on every core) and a run
    with another ample time limit give the same result as an idle run. (Before: 1 s of wall
    clock ended it, and the iteration counts and trees differed.)"""
    occ, p = _walled()
    idle = make("rrt_connect", workers=1).plan(jax.random.key(3), p)
    burn = _burners(os.cpu_count() or 2)
    try:
        time.sleep(0.3)
        loaded = make("rrt_connect", workers=1).plan(jax.random.key(3), p)
    finally:
        for b in burn:
            b.kill()
            b.wait()
    other_clock = make("rrt_connect", workers=1, time_limit=30.0).plan(jax.random.key(3), p)
    for r in (idle, loaded, other_clock):
        assert bool(r.extras["hit_max_iterations"][0]) and not bool(r.extras["hit_time_limit"][0])
        assert not bool(r.extras["exact"][0])
    for r in (loaded, other_clock):
        np.testing.assert_array_equal(np.asarray(r.extras["iterations"]), np.asarray(idle.extras["iterations"]))
        np.testing.assert_array_equal(np.asarray(r.expansions), np.asarray(idle.expansions))
        np.testing.assert_array_equal(np.asarray(r.path), np.asarray(idle.path))
        np.testing.assert_array_equal(np.asarray(r.visited), np.asarray(idle.visited))


@pytest.mark.parametrize("name", ["rrt", "rt_ompl"])
def test_which_bound_ended_the_solve(name):
    occ, p = _walled()
    clock = make(name, workers=1, time_limit=0.05, max_iterations=10**9, mode="full").plan(jax.random.key(0), p)
    assert bool(clock.extras["hit_time_limit"][0]) and not bool(clock.extras["hit_max_iterations"][0])
    assert float(clock.extras["solve_time"][0]) >= 0.05
    budget = make(name, workers=1, time_limit=60.0, max_iterations=300).plan(jax.random.key(0), p)
    assert bool(budget.extras["hit_max_iterations"][0]) and not bool(budget.extras["hit_time_limit"][0])
    assert 300 < int(budget.extras["iterations"][0]) < 400
    occ2 = np.zeros((16, 16), bool)
    easy = make(name, workers=1).plan(jax.random.key(0), pbjax.make_problems(occ2, np.array([2, 2]), np.array([13, 13])))
    assert bool(easy.extras["exact"][0])  # the first solution ended it: neither bound
    assert not bool(easy.extras["hit_max_iterations"][0]) and not bool(easy.extras["hit_time_limit"][0])


def test_defaults_are_an_iteration_budget_with_a_looser_clock():
    from pbjax.planners.ompl import DEFAULT_MAX_ITERATIONS, DEFAULT_TIME_LIMIT

    for name in ["rrt", "rrt_connect", "rrt_star", "prm", "sprm_ompl", "rt_ompl", "kpiece1"]:
        spec = make(name).spec
        assert spec.max_iterations == DEFAULT_MAX_ITERATIONS[name] and spec.time_limit == DEFAULT_TIME_LIMIT
    assert make("rrt", max_iterations=None).spec.max_iterations is None


# ------------------------------------------------------------------ memory
def test_memory_is_measured_per_solve():
    """``peak_memory_mb`` comes from the allocator: positive for every OMPL solve, at least
    the bytes of the roadmap's states, and larger for a PRM roadmap grown ten times longer.
    (Before: no per-solve figure; ``rss_growth_mb`` was 0 after a worker's first solve.)"""
    occ, p = _walled(64, 64, b=2)
    short = make("prm", workers=1, time_limit=60.0, max_iterations=2_000, mode="full").plan(jax.random.key(0), p)
    long = make("prm", workers=1, time_limit=60.0, max_iterations=20_000, mode="full").plan(jax.random.key(0), p)
    for r in (short, long):
        assert np.asarray(r.extras["memory_measured"]).all()
        mem = np.asarray(r.extras["peak_memory_mb"], np.float64)
        assert (mem > 0).all() and (mem < 1024).all()
        assert (mem * 2**20 >= np.asarray(r.expansions) * 2 * 8).all()  # at least the milestones' states
    assert (np.asarray(long.expansions) > 2 * np.asarray(short.expansions)).all()
    assert (np.asarray(long.extras["peak_memory_mb"]) > 2 * np.asarray(short.extras["peak_memory_mb"])).all()
    rrt = make("rrt_connect", workers=1).plan(jax.random.key(1), _walled(b=2)[1])
    assert (np.asarray(rrt.extras["peak_memory_mb"]) > 0).all()


def test_memory_estimate_without_mallinfo2(monkeypatch):
    from pbjax.planners import _ompl_worker as W

    monkeypatch.setattr(W, "heap_bytes", lambda: None)
    occ, p = _walled(b=2)
    r = make("rrt", workers=1, max_iterations=1_000).plan(jax.random.key(0), p)
    assert not np.asarray(r.extras["memory_measured"]).any()
    want = np.asarray(r.expansions, np.float64) * (8 * 2 + 128) / 2**20  # the documented estimate for a tree
    np.testing.assert_allclose(np.asarray(r.extras["peak_memory_mb"]), want, rtol=1e-6)

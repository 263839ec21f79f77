"""WPN, the waypoint planning network of PathBench (``wpn``, ``wpn_view``): a global kernel
proposes waypoints along its rollout and the batched A* (the local kernel) connects them.

**WPN-map** (``wpn``, the whole map known). The global kernel is any registered planner whose
``path`` is a rollout from the start (``make("wpn", global_kernel="online_lstm")``; the default
is :data:`DEFAULT_GLOBAL_KERNEL`, the shipped ``vin``). Its rollout, the prefix of a failed one
included, is cut into waypoints (:func:`rollout_waypoints`): blocked and out-of-map cells (a bad
kernel's) dropped, every loop (the stretch between two visits of a cell) cut out, a failed
rollout cut at its closest approach to the goal; of what is left, the cells at every
``every``-th step and the last one, then always the goal. Fixed spacing rather than the
rollout's turns: a greedy policy's rollout zig-zags, and a waypoint at every turn would make
many short segments that bring A* nothing but call overhead, while a fixed spacing bounds each
segment's search to a neighbourhood of about ``every`` cells of the rollout and lets A*
straighten the rollout's local detours inside it. With ``toward_goal`` only proposals closer to
the goal (octile distance) than the waypoint before them are kept: no effect on a good kernel's
deviation, a bounded detour for a bad one's (off by default: it costs the good kernel search).

The chain start -> w1 -> w2 -> ... -> goal is then connected in rounds; each round is one
batched A* over every still-needed segment of every problem (one :class:`~pbjax.types.Problems`
batch sharing the problems' map table, in chunks of a size fixed by the map shape, so a
benchmark compiles once per shape). A segment from an accepted waypoint that fails shows its
target unreachable from the start (move legality is symmetric), so the target is dropped, and
with it every later waypoint joined to it by successful segments (the same component); the
chain then goes on from the last accepted waypoint. After ``max_rounds`` rounds the last
accepted waypoint is joined to the goal directly. Every accepted waypoint is reachable from the
start, so a solvable problem is always solved, whatever the proposals were; an unsolvable one
is a failure with the legal partial path to the last accepted waypoint. The path is the
concatenation of optimal segments, so its detour comes only from the waypoints' route.

**WPN-view** (``wpn_view``, the map revealed as the agent moves). The agent's sensor is a fan
of ``8 view`` rays (:func:`view_rays`; ``view=32``, ``reach=32`` cells by default; ``view=1``
is the 8 rays of :func:`pbjax.grid.rays.ray_directions`), each seeing up to and including its
first blocked cell, the map's edge or its ``reach``-th cell; everything not seen counts as
free. In rounds: a plan from the agent's cell on the seen map, by the WPN-map planner above
(global kernel and A*) on round 0 and every ``global_every``-th round where set, else by A*
alone to the goal; then the agent follows it one move per step, looking along its rays at every
cell, until a cell the rest of its plan passes (a cell entered, or a corner cell of a diagonal
move) is seen blocked: it stops there and the next round replans (with ``replan_every=k``,
also after ``k`` moves of a plan). (Seeing only adds blocked cells, so a plan none of whose
cells is seen blocked stays a shortest path on the seen map.)
The true map is read only by the simulated rays, at the agent's cells. Every move is checked
before it is made: its cells are the agent's neighbours, which its rays have just seen, so the
walked path is always legal. A problem whose seen map already has no path to the goal is
unsolvable on the true map too (seen blocked cells are blocked) and fails; one still replanning
after ``max_replans`` rounds fails. WPN-view keeps only proposals that approach the goal
(``toward_goal``). The walks run in calls of a few moves on chunks of the problems still
walking (finished ones retired; chunk sizes from a fixed set, so a few compiles per shape).

Search space (``visited``): the union of the cells the local A* expanded for every segment it
searched (the failed and the unused ones too) and the global kernel's ``visited`` cells (for the
learned planners its rollout: the kernel's own search). ``expansions``: the A* expansions plus
the global kernel's. WPN-view adds these over all its rounds.

Extras, ``wpn``: ``waypoints: float32[B, W, 2]`` (the accepted chain, start to goal, padded by
repeating the last) and ``num_waypoints``, ``segments`` (A* segments searched), ``rounds`` (A*
rounds used), ``global_stop`` (the kernel's ``extras["stop"]`` where it has one). ``wpn_view``:
``replans``, ``stop`` (1 goal, 2 no path on the seen map, 3 out of rounds or path buffer),
``rounds``, ``segments``. Trace (``trace=True``): ``wpn`` adds ``trace: int32[B, *S]``, the step
at which each cell was searched: the global kernel's rollout first (its steps), then A*'s
expansions segment after segment, -1 for cells never searched (so ``trace >= 0`` is
``visited``); ``wpn_view`` adds ``trace_points`` / ``trace_len`` (the walked trajectory) and
``seen: bool[B, *S]``.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.grid.field import default_max_len
from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.planners.registry import make, names, register
from pbjax.planners.trace import trace_option
from pbjax.types import PlanResult, Problems

__all__ = ["WPNPlanner", "WPNViewPlanner", "DEFAULT_GLOBAL_KERNEL", "default_global_kernel", "rollout_waypoints"]

_SEGMENT_BYTES = 48 << 20  # memory of one chunk of segments' A* results (paths, visited, trace)
_WALK_STEPS = 8  # WPN-view: steps per call of the walk before the finished walks are retired
_MASK_BYTES = 16 << 20  # WPN-view: the largest plan-cell table padded to the whole batch (one walk compile per chunk size)


#: the global kernel ``make("wpn")`` uses (see ``docs/learned-planners.md`` §6 for the measurements
#: behind the choice); any registered rollout planner can be passed as ``global_kernel``
DEFAULT_GLOBAL_KERNEL = "vin"


def default_global_kernel() -> str:
    """The global kernel ``make("wpn")`` uses: :data:`DEFAULT_GLOBAL_KERNEL`."""
    return DEFAULT_GLOBAL_KERNEL


def rollout_waypoints(path, path_len, occupancy, start, goal, every: int, width: int, toward_goal: bool = False):
    """Waypoint candidates from global rollouts, on the host.

    Args:
      path: ``[B, T, 2]`` rollouts (rounded to cells), ``path_len: int[B]``.
      occupancy: ``bool[B, H, W]``; proposals on blocked or out-of-map cells are dropped.
      start, goal: ``int[B, 2]``.
      every: spacing in rollout steps.
      width: the candidate buffer ``W`` (static).
      toward_goal: keep only proposals closer to the goal (octile distance) than the one
        before them (WPN-view: bad proposals cannot send the agent round the map).

    Returns:
      ``(cand int32[B, W, 2], count int32[B])``: per problem the start (index 0), then the
      rollout's free in-map cells with every loop (the stretch between two visits of a cell)
      cut out, up to the goal or, where the rollout did not reach it, its closest approach
      (octile distance): every ``every``-th of those cells and the last; then the goal.
    """
    path = np.rint(np.asarray(path, np.float64)).astype(np.int64)
    plen = np.asarray(path_len, np.int64)
    occ = np.asarray(occupancy, bool)
    start = np.asarray(start, np.int64)
    goal = np.asarray(goal, np.int64)
    b, t = path.shape[:2]
    h, w = occ.shape[1:]
    r, c = path[..., 0], path[..., 1]
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    usable = np.zeros_like(inside)
    usable[inside] = ~occ[np.nonzero(inside)[0], r[inside], c[inside]]
    usable &= np.arange(t)[None] < plen[:, None]
    cand = np.zeros((b, width, 2), np.int32)
    count = np.zeros(b, np.int32)
    for i in range(b):
        gl = tuple(goal[i])
        seq = [tuple(start[i])]
        where = {seq[0]: 0}
        for q in map(tuple, path[i, usable[i]]):
            j = where.get(q)
            if j is not None:  # back at an earlier cell: cut the loop out
                for dead in seq[j + 1 :]:
                    del where[dead]
                del seq[j + 1 :]
            else:
                where[q] = len(seq)
                seq.append(q)
        if gl in where:
            del seq[where[gl] + 1 :]
        else:  # a rollout that did not reach the goal: its prefix up to its closest approach
            d = np.abs(np.asarray(seq) - goal[i])
            del seq[int(np.argmin(d.max(1) + (math.sqrt(2) - 1) * d.min(1))) + 1 :]
        chain = seq[:1] + seq[every::every]
        if len(seq) > 1 and chain[-1] != seq[-1]:
            chain.append(seq[-1])
        if toward_goal:
            kept = [chain[0]]
            for q in chain[1:]:
                if _octile(q, gl) < _octile(kept[-1], gl):
                    kept.append(q)
            chain = kept
        if chain[-1] != gl:
            chain.append(gl)  # always end with the goal
        pts = np.asarray(chain, np.int64)
        if len(pts) > width:  # keep the start, the goal and the latest proposals that fit
            pts = np.concatenate([pts[:1], pts[len(pts) - width + 1 :]])
        cand[i, : len(pts)] = pts
        cand[i, len(pts) :] = pts[-1]
        count[i] = len(pts)
    return cand, count


def _octile(a, b) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (math.sqrt(2) - 1) * min(dr, dc)


def _bucket(n: int, b: int) -> int:
    """The batch size a round of ``n`` of ``b`` problems is padded to: ``b`` up to 64, else the
    smallest of ``8, 32, 128, ..., b`` that holds ``n`` (a few compiles per shape, never one per round)."""
    if b <= 64:
        return b
    s = 8
    while s < n:
        s *= 4
    return min(s, b)


class WPNPlanner:
    """WPN-map: global-kernel waypoints connected by the batched A* (see the module docstring).

    Args:
      name: the planner's name.
      global_kernel: a registered planner's name or a planner object (its ``path`` is the rollout).
      global_options: options for ``make(global_kernel, **global_options)``.
      every: waypoint spacing in rollout steps (>= 1).
      max_rounds: A* rounds of the waypoint chain before the last accepted waypoint is joined
        to the goal directly (>= 1).
      movement: the local A*'s movement model (the model the paths follow and are judged under).
      max_path_len: path buffer length ``L`` (default :func:`pbjax.grid.field.default_max_len`);
        a path that does not fit is returned empty with ``extras["truncated"]``.
      trace: also return ``extras["trace"]``.
      toward_goal: keep only proposals closer to the goal than the waypoint before them.
      shortcut: one more A* round that skips every other waypoint where the direct segment
        is shorter (:meth:`_Chains.shortcut`).
    """

    def __init__(self, name="wpn", global_kernel=None, global_options=None, every=8, max_rounds=3,
                 movement=None, max_path_len=None, trace=False, toward_goal=False, shortcut=False):
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"every: must be an integer >= 1 (rollout steps between waypoints), got {every!r}")
        if isinstance(max_rounds, bool) or not isinstance(max_rounds, (int, np.integer)) or max_rounds < 1:
            raise ValueError(f"max_rounds: must be an integer >= 1, got {max_rounds!r}")
        if max_path_len is not None and (isinstance(max_path_len, bool) or int(max_path_len) < 1):
            raise ValueError(f"max_path_len: must be a positive number of waypoints, got {max_path_len!r}")
        if global_options is not None and not isinstance(global_options, dict):
            raise TypeError(f"global_options: expected a dict of options for the global kernel, got {global_options!r}")
        self.name = name
        self.movement = as_movement(movement, where=f"planner {name!r}: movement").resolve(2)
        if global_kernel is None:
            global_kernel = default_global_kernel()
        if isinstance(global_kernel, str):
            if global_kernel in ("wpn", "wpn_view"):
                raise ValueError(f"global_kernel: {global_kernel!r} cannot be its own global kernel")
            self.global_name = global_kernel
            self.global_kernel = make(global_kernel, **(global_options or {}))
        elif hasattr(global_kernel, "plan"):
            if global_options:
                raise ValueError("global_options: only for a global_kernel given by name")
            self.global_name = getattr(global_kernel, "name", type(global_kernel).__name__)
            self.global_kernel = global_kernel
        else:
            raise TypeError(f"global_kernel: expected a planner name or a planner object, got {global_kernel!r}")
        if not isinstance(toward_goal, bool):
            raise ValueError(f"toward_goal: must be True or False, got {toward_goal!r}")
        self.toward_goal = toward_goal
        if not isinstance(shortcut, bool):
            raise ValueError(f"shortcut: must be True or False, got {shortcut!r}")
        self.shortcut = shortcut
        self.every = int(every)
        self.max_rounds = int(max_rounds)
        self.max_path_len = None if max_path_len is None else int(max_path_len)
        self.trace = bool(trace_option(trace))
        self.local = make("astar", movement=self.movement, **trace_option(trace))

    def __repr__(self):
        return (f"{type(self).__name__}({self.name!r}, global_kernel={self.global_name!r}, every={self.every}, "
                f"max_rounds={self.max_rounds}, movement={self.movement!r})")

    # -- sizes (static: functions of the map shape and the options only)

    def path_buffer(self, shape) -> int:
        return self.max_path_len if self.max_path_len is not None else int(default_max_len(tuple(shape)))

    def _chunk(self, shape) -> int:
        cells = int(np.prod(shape))
        per = cells * (1 + (4 if self.trace else 0)) + 8 * int(default_max_len(tuple(shape)))
        c = 512
        while c > 8 and c * per > _SEGMENT_BYTES:
            c //= 2
        return c

    # -- the plan

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem: the global rollout, its waypoints, the A* chain (see the module)."""
        if problems.ndim != 2:
            raise ValueError(f"problems: planner {self.name!r} handles 2D maps only, got {problems.ndim}D")
        out = self._plan_arrays(key, problems)
        return self._result(out, problems.batch_size)

    def _result(self, out, b):
        extras = {
            "waypoints": jnp.asarray(out["waypoints"], jnp.float32),
            "num_waypoints": jnp.asarray(out["num_waypoints"], jnp.int32),
            "segments": jnp.asarray(out["segments"], jnp.int32),
            "rounds": jnp.asarray(np.full(b, out["rounds"]), jnp.int32),
            "truncated": jnp.asarray(out["truncated"]),
        }
        if out["global_stop"] is not None:
            extras["global_stop"] = jnp.asarray(out["global_stop"], jnp.int32)
        if self.trace:
            extras["trace"] = out["trace"]
        return PlanResult(
            path=jnp.asarray(out["path"], jnp.float32),
            path_len=jnp.asarray(out["path_len"], jnp.int32),
            visited=out["visited"],
            expansions=jnp.asarray(out["expansions"], jnp.int32),
            extras=extras,
        )

    def _plan_arrays(self, key, problems: Problems, toward_goal: bool | None = None) -> dict:
        """The plan of a batch as host arrays (``visited`` / ``trace`` on the device)."""
        b = problems.batch_size
        shape = tuple(problems.shape)
        g = self.global_kernel.plan(key, problems)
        gpath = np.asarray(g.path)
        glen = np.asarray(g.path_len)
        width = 3 + (gpath.shape[1] - 1) // self.every
        occ = np.asarray(problems.occupancy)
        cand, count = rollout_waypoints(gpath, glen, occ, np.asarray(problems.start), np.asarray(problems.goal),
                                        self.every, width, self.toward_goal if toward_goal is None else toward_goal)
        gvis = None if g.visited is None else jnp.asarray(g.visited, bool)
        gexp = np.asarray(g.expansions, np.int64)
        gstop = g.extras.get("stop") if isinstance(g.extras, dict) else None
        # the global part of the trace: each rollout cell's first step along the rollout
        base = np.zeros(b, np.int64)
        trace0 = None
        if self.trace:  # the global kernel's visited cells, at their first step along its rollout (else 0)
            trace0 = np.full((b,) + shape, -1, np.int64)
            if gvis is not None:
                gv = np.asarray(gvis)
                rp = np.rint(gpath).astype(np.int64)
                for i in range(b):
                    n = int(glen[i])
                    for s in range(n - 1, -1, -1):  # reversed: the first visit wins
                        r, c = rp[i, s]
                        if 0 <= r < shape[0] and 0 <= c < shape[1] and gv[i, r, c]:
                            trace0[i, r, c] = s
                    trace0[i][gv[i] & (trace0[i] < 0)] = 0
                    base[i] = int(trace0[i].max()) + 1
        chains = _Chains(self, problems, cand, count, base)
        chains.run()
        if self.shortcut:
            chains.shortcut()
        L = self.path_buffer(shape)
        path, plen, trunc, wp, nwp = chains.assemble(L, width)
        visited = chains.visited if gvis is None else chains.visited | gvis
        trace = None
        if self.trace:
            t0 = jnp.asarray(trace0, jnp.int32)
            ta = chains.trace
            big = jnp.iinfo(jnp.int32).max
            m = jnp.minimum(jnp.where(t0 >= 0, t0, big), ta)
            trace = jnp.where(m == big, -1, m).astype(jnp.int32)
        return dict(path=path, path_len=plen, truncated=trunc, waypoints=wp, num_waypoints=nwp,
                    visited=visited, expansions=gexp + chains.expansions, segments=chains.segments,
                    rounds=chains.rounds, global_stop=None if gstop is None else np.asarray(gstop), trace=trace,
                    solved=chains.solved, failed=chains.failed)


@partial(jax.jit, donate_argnums=(0,))
def _or_into(acc, rows, vis):
    return acc.at[rows].max(vis, mode="drop")


@partial(jax.jit, donate_argnums=(0,))
def _min_into(acc, rows, trace, offset):
    big = jnp.iinfo(jnp.int32).max
    t = jnp.where(trace >= 0, trace + offset[:, None, None], big)
    return acc.at[rows].min(t, mode="drop")


class _Chains:
    """The waypoint chains of one batch, connected in rounds of batched A* (host-side book-keeping)."""

    def __init__(self, planner: WPNPlanner, problems: Problems, cand, count, base):
        self.p = planner
        self.problems = problems
        self.cand, self.count = cand, count
        b = problems.batch_size
        self.b = b
        self.shape = tuple(problems.shape)
        self.accepted = [[0] for _ in range(b)]
        self.dropped = [set() for _ in range(b)]
        self.solved = np.zeros(b, bool)
        self.failed = np.zeros(b, bool)
        self.cache = {}  # (problem, i, j) -> (ok, path int32[n, 2])
        self.visited = jnp.zeros((b,) + self.shape, bool)
        self.trace = jnp.full((b,) + self.shape, jnp.iinfo(jnp.int32).max, jnp.int32) if planner.trace else None
        self.expansions = np.zeros(b, np.int64)
        self.offset = np.asarray(base, np.int64).copy()  # next trace step of each problem
        self.segments = np.zeros(b, np.int64)
        self.rounds = 0
        for i in range(b):
            self._resolve(i)

    def _remaining(self, i):
        a = self.accepted[i][-1]
        return [j for j in range(a + 1, int(self.count[i])) if j not in self.dropped[i]]

    def _resolve(self, i):
        """Accepts and drops waypoints of problem ``i`` as far as the cached segments tell."""
        last = int(self.count[i]) - 1
        while not (self.solved[i] or self.failed[i]):
            a = self.accepted[i][-1]
            if a == last:
                self.solved[i] = True
                return
            rem = self._remaining(i)
            if not rem:
                self.failed[i] = True
                return
            j = rem[0]
            seg = self.cache.get((i, a, j))
            if seg is None:
                return
            if seg[0]:
                self.accepted[i].append(j)
                continue
            # j is not reachable from a (so not from the start): drop it and its component
            self.dropped[i].add(j)
            k = j
            for nxt in rem[1:]:
                s2 = self.cache.get((i, k, nxt))
                if s2 is None or not s2[0]:
                    break
                self.dropped[i].add(nxt)
                k = nxt
            if last in self.dropped[i]:
                self.failed[i] = True

    def _needed(self, final: bool):
        need = []
        for i in range(self.b):
            if self.solved[i] or self.failed[i]:
                continue
            a = self.accepted[i][-1]
            if final:
                pairs = [(a, int(self.count[i]) - 1)]
            else:
                chain = [a] + self._remaining(i)
                pairs = list(zip(chain[:-1], chain[1:]))
            need += [(i, x, y) for x, y in pairs if (i, x, y) not in self.cache]
        return need

    def run(self):
        for r in range(self.p.max_rounds + 1):
            need = self._needed(final=r == self.p.max_rounds)
            if not need:
                break
            self._search(need)
            self.rounds += 1
            for i in range(self.b):
                self._resolve(i)
        if r == self.p.max_rounds:  # the direct segments to the goal decide the rest
            for i in range(self.b):
                if not (self.solved[i] or self.failed[i]):
                    a = self.accepted[i][-1]
                    last = int(self.count[i]) - 1
                    ok = self.cache.get((i, a, last), (False,))[0]
                    if ok:
                        self.accepted[i].append(last)
                        self.solved[i] = True
                    else:
                        self.failed[i] = True

    def shortcut(self):
        """One more batched A* round: for every solved chain, each pair of consecutive segments
        ``a_k -> a_k+1 -> a_k+2`` (``k`` even) is replaced by the direct segment ``a_k -> a_k+2``
        where that is shorter."""
        solved = [i for i in range(self.b) if self.solved[i]]
        need = [(i, acc[k], acc[k + 2]) for i in solved for acc in [self.accepted[i]] for k in range(0, len(acc) - 2, 2)]
        need = [q for q in need if q not in self.cache]
        if not need:
            return
        self._search(need)
        self.rounds += 1

        def length(q):
            p = self.cache[q][1].astype(np.float64)
            return float(np.sqrt((np.diff(p, axis=0) ** 2).sum(1)).sum())

        for i in solved:
            acc, new = self.accepted[i], [self.accepted[i][0]]
            for k in range(0, len(acc) - 1, 2):
                if k + 2 < len(acc):
                    direct = self.cache[(i, acc[k], acc[k + 2])]
                    if direct[0] and length((i, acc[k], acc[k + 2])) < (
                            length((i, acc[k], acc[k + 1])) + length((i, acc[k + 1], acc[k + 2])) - 1e-6):
                        new.append(acc[k + 2])
                        continue
                    new += [acc[k + 1], acc[k + 2]]
                else:
                    new.append(acc[k + 1])
            self.accepted[i] = new

    def _search(self, need):
        """One round: the batched A* over the segments ``need`` (``(problem, i, j)``), in chunks."""
        pr = self.problems
        c = self.p._chunk(self.shape)
        rows_all = np.arange(self.b) if pr.map_index is None else np.asarray(pr.map_index)
        key = jax.random.key(0)
        for lo in range(0, len(need), c):
            part = need[lo : lo + c]
            n = len(part)
            pid = np.asarray([q[0] for q in part], np.int64)
            s = self.cand[pid, [q[1] for q in part]]
            g = self.cand[pid, [q[2] for q in part]]
            pad = c - n
            rows = np.concatenate([rows_all[pid], np.full(pad, rows_all[pid[0]])]).astype(np.int32)
            s = np.concatenate([s, np.repeat(s[:1], pad, 0)]).astype(np.int32)
            g = np.concatenate([g, np.repeat(s[:1], pad, 0)]).astype(np.int32)  # padding: start == goal
            seg = Problems(
                maps=pr.maps, start=jnp.asarray(s), goal=jnp.asarray(g),
                extent=jnp.broadcast_to(jnp.asarray(self.shape, jnp.int32), (c, 2)),
                optimal=jnp.full((c,), jnp.nan, jnp.float32), resolution=jnp.ones((c,), jnp.float32),
                map_id=jnp.zeros((c,), jnp.int32), family_id=jnp.zeros((c,), jnp.int32),
                map_index=jnp.asarray(rows),
            )
            res = self.p.local.plan(key, seg)
            plen = np.asarray(res.path_len)[:n]
            exp = np.asarray(res.expansions)[:n].astype(np.int64)
            paths = np.asarray(res.path)[:n, : max(int(plen.max()), 1)].astype(np.int32)
            dest = np.concatenate([pid, np.full(pad, self.b)]).astype(np.int32)  # padding rows are dropped
            self.visited = _or_into(self.visited, jnp.asarray(dest), res.visited)
            if self.trace is not None:
                off = np.zeros(c, np.int64)
                for k in range(n):  # the segments' expansions follow each other per problem
                    off[k] = self.offset[pid[k]]
                    self.offset[pid[k]] += exp[k]
                self.trace = _min_into(self.trace, jnp.asarray(dest), res.extras["trace"], jnp.asarray(off, jnp.int32))
            np.add.at(self.expansions, pid, exp)
            np.add.at(self.segments, pid, 1)
            for k, q in enumerate(part):
                self.cache[q] = (bool(plen[k] > 0), paths[k, : plen[k]])

    def assemble(self, L, width):
        """``(path int32[B, L, 2], path_len, truncated, waypoints [B, width, 2], num_waypoints)``."""
        b = self.b
        path = np.zeros((b, L, 2), np.int32)
        plen = np.zeros(b, np.int32)
        trunc = np.zeros(b, bool)
        wp = np.zeros((b, width, 2), np.int32)
        nwp = np.zeros(b, np.int32)
        for i in range(b):
            acc = self.accepted[i]
            pts = self.cand[i, acc]
            wp[i, : len(acc)] = pts
            wp[i, len(acc) :] = pts[-1]
            nwp[i] = len(acc)
            parts = [self.cand[i, :1]]
            for x, y in zip(acc[:-1], acc[1:]):
                parts.append(self.cache[(i, x, y)][1][1:])
            cells = np.concatenate(parts)
            if len(cells) > L:
                trunc[i] = True
                continue
            path[i, : len(cells)] = cells
            path[i, len(cells) :] = cells[-1]
            plen[i] = len(cells)
        return path, plen, trunc, wp, nwp


@register("wpn", family="learned", backend="jax", dims=(2,))
def make_wpn(global_kernel=None, global_options=None, every=8, max_rounds=3, movement=None, max_path_len=None,
             trace=False, toward_goal=False, shortcut=False):
    """Waypoint planning network (WPN-map): global-kernel waypoints joined by the batched A*."""
    return WPNPlanner("wpn", global_kernel, global_options, every, max_rounds, movement, max_path_len, trace,
                      toward_goal, shortcut)


# ---------------------------------------------------------------------------------------------
# WPN-view


def view_rays(view: int, reach: int) -> np.ndarray:
    """The WPN-view sensor's rays: ``int32[8 view, reach, 2]`` cell offsets from the agent.

    Ray ``k`` points at the ``k``-th cell ``d`` of the square ring at Chebyshev distance
    ``view`` (``8 view`` cells, clockwise from ``(-view, -view)``); its ``s``-th cell is
    ``s d / view`` rounded half away from zero, one cell per Chebyshev ring, so each ray is an
    8-connected digital line. ``view=1`` gives the 8 rays of :func:`pbjax.grid.rays.ray_directions`;
    with ``view >= reach`` every cell within Chebyshev distance ``reach`` lies on a ray (the
    rays of two neighbouring ring cells meet every inner ring in the same or adjacent cells).
    """
    v = int(view)
    ring = ([(-v, c) for c in range(-v, v)] + [(r, v) for r in range(-v, v)]
            + [(v, c) for c in range(v, -v, -1)] + [(r, -v) for r in range(v, -v, -1)])
    d = np.asarray(ring, np.int64)[:, None, :]
    s = np.arange(1, int(reach) + 1, dtype=np.int64)[None, :, None]
    return (np.sign(d) * ((2 * s * np.abs(d) + v) // (2 * v))).astype(np.int32)


def _padded(true, reach: int):
    """``bool[n, (H + 2 reach) (W + 2 reach)]``: the maps in a blocked frame ``reach`` wide, flat
    (every ray cell of an agent inside the map lies in it, so the rays need no bounds checks)."""
    return jnp.pad(true, ((0, 0), (reach, reach), (reach, reach)), constant_values=True).reshape(true.shape[0], -1)


def _look(framed, frows, pos, rays, hw):
    """What the rays from ``pos`` meet: ``(ends, ends_in, first)``.

    ``framed``: the true maps through :func:`_padded` (``frows``: each walker's row of it). Only
    the cells along the rays (``rays``: :func:`view_rays`) up to the first blocked one (or the
    edge) are read; ``ends: int32[n, R, 2]`` are the first blocked cells, ``ends_in`` where a ray
    met one inside the ``hw = (H, W)`` map, ``first`` the index along each ray of its last
    cell seen.
    """
    R, reach = rays.shape[:2]
    wf = hw[1] + 2 * reach
    flat = (pos[:, 0] + reach) * wf + pos[:, 1] + reach
    idx = flat[:, None] + (rays[..., 0] * wf + rays[..., 1]).reshape(1, -1)
    blk = framed[frows[:, None], idx].reshape(pos.shape[0], R, reach)
    hit = jnp.any(blk, -1)  # a ray shorter than the map may end on a free cell
    first = jnp.where(hit, jnp.argmax(blk, -1), reach - 1)
    ends = pos[:, None, :] + rays[jnp.arange(R)[None], first]
    ends_in = hit & jnp.all((ends >= 0) & (ends < jnp.asarray(hw, jnp.int32)), -1)
    return ends, ends_in, first


def _mark_seen(seen, pos, rays, first):
    """``seen`` with every cell the rays from ``pos`` reach (up to ``first``) set."""
    n, h, w = seen.shape
    reach = rays.shape[1]
    cells = pos[:, None, None, :] + rays[None]
    ok = jnp.all((cells >= 0) & (cells < jnp.asarray((h, w), jnp.int32)), -1) & (jnp.arange(reach)[None, None, :] <= first[..., None])
    rr = jnp.where(ok, jnp.arange(n)[:, None, None], n)
    seen = seen.at[rr, cells[..., 0], cells[..., 1]].set(True, mode="drop")
    return seen.at[jnp.arange(n), pos[:, 0], pos[:, 1]].set(True)


def _mark_known(known: np.ndarray, rows: np.ndarray, ends: np.ndarray, ends_in: np.ndarray):
    """Marks the blocked cells ``ends`` (``[..., n, R, 2]`` where ``ends_in``) of the walkers'
    problems ``rows`` in the host array ``known`` (in place)."""
    i = np.nonzero(ends_in)
    e = ends[i]
    known[rows[i[-2]], e[:, 0], e[:, 1]] = True


@partial(jax.jit, static_argnames=("record_seen",))
def _sense_jit(framed, seen, pos, rays, *, record_seen: bool):
    """The first look of every problem (from its start): ``(ends, ends_in, seen)``."""
    n = pos.shape[0]
    ends, ends_in, first = _look(framed, jnp.arange(n), pos, rays, seen.shape[1:])
    if record_seen:
        seen = _mark_seen(seen, pos, rays, first)
    return ends, ends_in, seen


@partial(jax.jit, static_argnames=("record_seen",))
def _follow(framed, frows, seen, mask, mrows, window, left, room, rays, *, record_seen: bool):
    """Walks ``window[:, 0] -> window[:, 1] -> ...`` (the next cells of each plan) one move per
    step, looking along the rays at every cell, until the end of the window, the goal (status 1,
    ``left`` moves of the plan were left), a newly seen blocked cell the rest of the plan passes
    (``mask[mrows]``; status 2: replan) or ``room`` moves (status 3: the path buffer is full);
    status 0: still walking. The true maps (rows ``frows`` of ``framed``, :func:`_padded`) are
    read only through :func:`_look`; ``seen`` (the walkers' own rows) is updated with
    ``record_seen``.

    Returns ``(ends int32[S, n, R, 2], ends_in bool[S, n, R], looks, seen, status, moved)``:
    the blocked cells met at each of the ``looks`` steps taken (``S`` = the window's moves).
    """
    n, steps = window.shape[0], window.shape[1] - 1
    h, w = mask.shape[1:]
    R = rays.shape[0]
    rows = jnp.arange(n)

    def body(c):
        t, ends_buf, in_buf, seen, status, moved = c
        pos = window[rows, moved]  # a stopped walk stays (and looks again) where it stopped
        ends, ends_in, first = _look(framed, frows, pos, rays, (h, w))
        if record_seen:
            seen = _mark_seen(seen, pos, rays, first)
        hit = jnp.any(ends_in & mask[mrows[:, None], jnp.clip(ends[..., 0], 0, h - 1), jnp.clip(ends[..., 1], 0, w - 1)], -1)
        now = jnp.where(t >= left, 1, jnp.where(hit, 2, jnp.where(t >= room, 3, 0)))
        status = jnp.where(status == 0, now, status)
        return (t + 1, ends_buf.at[t].set(ends), in_buf.at[t].set(ends_in), seen, status,
                moved + (status == 0).astype(moved.dtype))

    c0 = (jnp.int32(0), jnp.zeros((steps, n, R, 2), jnp.int32), jnp.zeros((steps, n, R), bool), seen,
          jnp.zeros(n, jnp.int32), jnp.zeros(n, jnp.int32))
    t, ends_buf, in_buf, seen, status, moved = jax.lax.while_loop(lambda c: jnp.any(c[4] == 0) & (c[0] < steps), body, c0)
    return ends_buf, in_buf, t, seen, status, moved


def _chunk_sizes(most: int) -> list:
    """The batch sizes WPN-view's per-round A* calls take, largest first: ``most`` and those of
    1, 8, 64 below it. A round's problems go in calls of the largest size that what is left
    fills (10 problems under ``most = 32``: 8, 1, 1), so no call pads, and each size compiles
    once per map shape."""
    return sorted({most, *(z for z in (1, 8, 64) if z < most)}, reverse=True)


def _walk_chunk(shape) -> int:
    """The largest chunk of problems per call of the walk (a function of the map shape only)."""
    c = 512
    while c > 8 and c * int(np.prod(shape)) > (16 << 20):
        c //= 2
    return c


class WPNViewPlanner:
    """WPN-view: WPN on the map seen so far, replanned as the rays reveal it (module docstring).

    Args: those of :class:`WPNPlanner`, and
      max_replans: rounds of planning before a problem still on its way counts as failed
        (default ``H + W``).
      global_every: the global kernel proposes waypoints (from the agent's cell, on the seen
        map) on rounds ``0, global_every, 2 global_every, ...``; the other rounds plan by A*
        alone on the seen map. None (default): the global kernel proposes once, from the start.
      view: the sensor's ``8 view`` rays (:func:`view_rays`; 1 = the 8 compass rays).
      reach: cells along each ray (default 32; None: the map's larger side).
      replan_every: plan again after at most this many moves of a plan, even where it is not
        seen blocked (each such round counts in ``replans``); None (default): walk a plan until
        it is seen blocked or reaches the goal. Unseen cells counting as free, a plan that is
        not blocked stays a shortest path on the seen map, so this changes only which of
        equally short ways the agent takes (or, for a replanning search that prices unseen
        cells, lets new views change the choice).
    """

    def __init__(self, name="wpn_view", global_kernel=None, global_options=None, every=8, max_rounds=3,
                 max_replans=None, movement=None, max_path_len=None, trace=False, global_every=None, view=32, reach=32,
                 replan_every=None):
        if isinstance(view, bool) or not isinstance(view, (int, np.integer)) or view < 1:
            raise ValueError(f"view: must be an integer >= 1 (8 view rays), got {view!r}")
        if reach is not None and (isinstance(reach, bool) or not isinstance(reach, (int, np.integer)) or reach < 1):
            raise ValueError(f"reach: must be an integer >= 1 (cells along each ray) or None, got {reach!r}")
        if replan_every is not None and (isinstance(replan_every, bool) or not isinstance(replan_every, (int, np.integer))
                                         or replan_every < 1):
            raise ValueError(f"replan_every: must be an integer >= 1 or None, got {replan_every!r}")
        self.view = int(view)
        self.reach = None if reach is None else int(reach)
        self.replan_every = None if replan_every is None else int(replan_every)
        if global_every is not None and (isinstance(global_every, bool) or not isinstance(global_every, (int, np.integer))
                                         or global_every < 1):
            raise ValueError(f"global_every: must be an integer >= 1 or None, got {global_every!r}")
        self.global_every = None if global_every is None else int(global_every)
        if max_replans is not None and (isinstance(max_replans, bool) or not isinstance(max_replans, (int, np.integer))
                                        or max_replans < 1):
            raise ValueError(f"max_replans: must be an integer >= 1, got {max_replans!r}")
        self.name = name
        self.inner = WPNPlanner(name, global_kernel, global_options, every, max_rounds, movement, max_path_len, False)
        self.movement = self.inner.movement
        self.global_name = self.inner.global_name
        self.max_replans = None if max_replans is None else int(max_replans)
        self.trace = bool(trace_option(trace))

    def __repr__(self):
        return (f"{type(self).__name__}({self.name!r}, global_kernel={self.global_name!r}, every={self.inner.every}, "
                f"max_replans={self.max_replans}, movement={self.movement!r})")

    def _seen_astar(self, known, act, pos, goal, visited):
        """A* from ``pos`` to ``goal`` on the seen maps of the problems ``act``, in chunks of
        sizes from a fixed set (:func:`_chunk_sizes`; an A* call costs per row, a padding row
        too, so none pads): ``(path [m, T, 2], path_len (0: no path), expansions, visited)``,
        the problems' A* search added to ``visited``."""
        shape = known.shape[1:]
        sizes = _chunk_sizes(self.inner._chunk(shape))  # ends in 1, so every call is full
        table = jnp.asarray(known)
        m = len(act)
        paths, plen, exp = [], np.zeros(m, np.int32), np.zeros(m, np.int64)
        lo = 0
        while lo < m:
            c = next(z for z in sizes if z <= m - lo)
            sel = act[lo : lo + c].astype(np.int32)
            seg = Problems(  # host arrays: no eager device ops per call
                maps=table, start=pos[lo : lo + c].astype(np.int32), goal=goal[lo : lo + c].astype(np.int32),
                extent=np.broadcast_to(np.asarray(shape, np.int32), (c, 2)), optimal=np.full(c, np.nan, np.float32),
                resolution=np.ones(c, np.float32), map_id=np.zeros(c, np.int32), family_id=np.zeros(c, np.int32),
                map_index=sel,
            )
            res = self.inner.local.plan(jax.random.key(0), seg)
            pl = np.asarray(res.path_len)
            plen[lo : lo + c] = pl
            exp[lo : lo + c] = np.asarray(res.expansions)
            paths.append(np.asarray(res.path)[:, : max(int(pl.max()), 1)].astype(np.int32))
            visited = _or_into(visited, jnp.asarray(sel), res.visited)
            lo += c
        t = max(p.shape[1] for p in paths)
        path = np.concatenate([np.concatenate([p, np.repeat(p[:, -1:], t - p.shape[1], 1)], 1) for p in paths])
        return path, plen, exp, visited

    def _walk(self, framed, known, seen, walked, wlen, act, plan, plen, rays):
        """Walks the plans of the problems ``act`` (updating the host arrays in place): calls of
        :data:`_WALK_STEPS` moves on chunks of the problems still walking, which read the true
        maps (``framed``, :func:`_padded`) and the plans' cells (one device copy per round) by
        index, so a call moves only what its rays meet. Returns their statuses (1 goal, 2
        replan, 3 path buffer full): a walk that stops after ``replan_every`` moves short of its
        plan's end asks for a new round (2)."""
        m = len(act)
        shape = known.shape[1:]
        L = walked.shape[1]
        c = _walk_chunk(shape)
        st = np.zeros(m, np.int32)
        at = np.zeros(m, np.int64)
        end = plen - 1 if self.replan_every is None else np.minimum(plen - 1, self.replan_every)
        # the cells each plan passes: the cells entered and the corner cells of its diagonal moves.
        # Rows past m pad the table to one row per problem of the batch where that is small, else
        # to a size of a fixed set, so the walk compiles a few times per shape, not once per round
        nb = known.shape[0]
        n_rows = nb if nb * int(np.prod(shape)) <= _MASK_BYTES else _bucket(m, nb)
        mask = np.zeros((n_rows,) + shape, bool)
        k, j = np.nonzero(np.arange(plan.shape[1])[None] < plen[:, None])
        nxt = np.minimum(j + 1, np.maximum(plen[k] - 1, 0))
        for a, b in ((plan[k, j], plan[k, j]), (plan[k, j], plan[k, nxt]), (plan[k, nxt], plan[k, j])):
            mask[k, a[:, 0], b[:, 1]] = True
        mask = jnp.asarray(mask)
        st[plen == 0] = 2
        live = np.nonzero(plen > 0)[0]
        ar = np.arange(_WALK_STEPS + 1)
        sizes = sorted({min(s, c) for s in (8, 32, 128, c)}, reverse=True)  # a few compiles per shape
        while len(live):
            lo = 0
            while lo < len(live):  # the live walks in chunks of those sizes, padding only the last
                n = next((s for s in sizes if s <= len(live) - lo), sizes[-1])
                part = live[lo : lo + n]
                lo += n
                sel = np.concatenate([part, np.full(n - len(part), part[0])])
                rows = act[sel]
                win = plan[sel[:, None], np.minimum(at[sel, None] + ar, np.maximum(plen[sel, None] - 1, 0))]
                left = np.where(np.arange(n) < len(part), end[sel] - at[sel], 0)  # the padding stops at once
                room = L - wlen[rows]
                ends, ends_in, looks, ss, s2, mv = _follow(framed, rows.astype(np.int32),
                                                           seen[rows] if self.trace else np.zeros((n, 1, 1), bool),
                                                           mask, sel.astype(np.int32), win.astype(np.int32),
                                                           left.astype(np.int32), room.astype(np.int32), rays,
                                                           record_seen=self.trace)
                q = len(part)
                r = rows[:q]
                looks = int(looks)
                _mark_known(known, r, np.asarray(ends)[:looks, :q], np.asarray(ends_in)[:looks, :q])
                if self.trace:
                    seen[r] = np.asarray(ss)[:q]
                mv = np.asarray(mv)[:q].astype(np.int64)
                ok = ar[None, :-1] < mv[:, None]  # the moves made: to win[:, 1], win[:, 2], ...
                walked[np.broadcast_to(r[:, None], ok.shape)[ok], (wlen[r][:, None] + ar[None, :-1])[ok]] = win[:q, 1:][ok]
                wlen[r] += mv.astype(wlen.dtype)
                at[part] += mv
                st[part] = np.asarray(s2)[:q]
            live = live[st[live] == 0]
        return np.where((st == 1) & (at < plen - 1), 2, st)

    def plan(self, key: jax.Array, problems: Problems) -> PlanResult:
        """Plans every problem seeing the map only along the rays from the cells walked."""
        if problems.ndim != 2:
            raise ValueError(f"problems: planner {self.name!r} handles 2D maps only, got {problems.ndim}D")
        b = problems.batch_size
        shape = tuple(problems.shape)
        L = self.inner.path_buffer(shape)
        rounds_cap = self.max_replans if self.max_replans is not None else sum(shape)
        if key is None:
            key = jax.random.key(0)
        start = np.asarray(problems.start, np.int32)
        goal = np.asarray(problems.goal, np.int32)
        known = np.zeros((b,) + shape, bool)
        seen = np.zeros((b,) + shape, bool)
        rays = jnp.asarray(view_rays(self.view, self.reach or max(shape)))
        framed = _padded(problems.occupancy, rays.shape[1])  # the true maps: read by the simulated rays only (_look)
        ends, ends_in, s = _sense_jit(framed, jnp.asarray(seen), jnp.asarray(start), rays, record_seen=self.trace)
        _mark_known(known, np.arange(b), np.asarray(ends), np.asarray(ends_in))
        seen = np.array(s)
        walked = np.repeat(start[:, None], L, 1)
        wlen = np.ones(b, np.int32)
        stop = np.where(np.all(start == goal, 1), 1, 0).astype(np.int32)
        replans = np.zeros(b, np.int32)
        segments = np.zeros(b, np.int64)
        expansions = np.zeros(b, np.int64)
        visited = jnp.zeros((b,) + shape, bool)
        rounds = 0
        for r in range(rounds_cap + 1):
            act = np.nonzero(stop == 0)[0]
            if not len(act):
                break
            if r == rounds_cap:
                stop[act] = 3
                break
            rounds += 1
            m = len(act)
            fresh = r == 0 or (self.global_every is not None and r % self.global_every == 0)
            if fresh:  # WPN on the seen maps
                n = _bucket(m, b)
                idx = np.concatenate([act, np.full(n - len(act), act[0])])
                sub = Problems(
                    maps=jnp.asarray(known[idx]), start=jnp.asarray(walked[idx, wlen[idx] - 1]),
                    goal=jnp.asarray(goal[idx]), extent=jnp.broadcast_to(jnp.asarray(shape, jnp.int32), (n, 2)),
                    optimal=jnp.full((n,), jnp.nan, jnp.float32), resolution=jnp.ones((n,), jnp.float32),
                    map_id=jnp.zeros((n,), jnp.int32), family_id=jnp.zeros((n,), jnp.int32),
                )
                out = self.inner._plan_arrays(jax.random.fold_in(key, r), sub, toward_goal=True)
                dest = np.concatenate([act, np.full(n - m, b)]).astype(np.int32)
                visited = _or_into(visited, jnp.asarray(dest), out["visited"])
                plan, plen = out["path"][:m], out["path_len"][:m].copy()
                nopath = out["failed"][:m] | out["truncated"][:m]
                expansions[act] += out["expansions"][:m]
                segments[act] += out["segments"][:m]
            else:  # A* alone from the agent's cell to the goal on the seen map
                plan, plen, exp, visited = self._seen_astar(known, act, walked[act, wlen[act] - 1], goal[act], visited)
                nopath = plen == 0
                expansions[act] += exp
                segments[act] += 1
            plen[nopath] = 0
            st = self._walk(framed, known, seen, walked, wlen, act, plan, plen, rays)
            st = np.where(nopath, 2, st)
            stop[act] = np.where(nopath, 2, np.where(st == 1, 1, np.where(st == 3, 3, 0)))
            replans[act] += (st == 2) & ~nopath
        ar = np.arange(L)[None]
        path = np.where((ar < wlen[:, None])[..., None], walked, walked[np.arange(b), wlen - 1][:, None])
        extras = {
            "replans": jnp.asarray(replans, jnp.int32),
            "stop": jnp.asarray(stop, jnp.int32),
            "rounds": jnp.asarray(np.full(b, rounds), jnp.int32),
            "segments": jnp.asarray(segments, jnp.int32),
        }
        if self.trace:
            extras |= {"trace_points": jnp.asarray(path, jnp.float32), "trace_len": jnp.asarray(wlen, jnp.int32),
                       "seen": jnp.asarray(seen)}
        return PlanResult(path=jnp.asarray(path, jnp.float32), path_len=jnp.asarray(wlen, jnp.int32), visited=visited,
                          expansions=jnp.asarray(expansions, jnp.int32), extras=extras)


@register("wpn_view", family="learned", backend="jax", dims=(2,))
def make_wpn_view(global_kernel=None, global_options=None, every=8, max_rounds=3, max_replans=None, movement=None,
                  max_path_len=None, trace=False, global_every=None, view=32, reach=32, replan_every=None):
    """WPN-view: WPN on the map its rays have revealed, replanning when its path is seen blocked."""
    return WPNViewPlanner("wpn_view", global_kernel, global_options, every, max_rounds, max_replans, movement,
                          max_path_len, trace, global_every, view, reach, replan_every)

"""Planning on an occupancy grid for a robot in the world frame, without ROS.

:class:`Navigator` turns a :class:`~pbjax.ros.grid.Grid`, the robot's position and a goal
(world metres) into a one-problem :class:`~pbjax.types.Problems` batch, plans it with any
registered planner (``pbjax.planners.make``), checks the returned path with the reference
checkers of :mod:`pbjax.moves` and gives it back in world coordinates.

The grid planned on:

1. blocked cells by the map_server loader's rule (:func:`pbjax.maps.io.ros.ros_occupancy`),
   with unknown cells (-1) blocked (``unknown="blocked"``), free (``"free"``: optimistic
   exploration) or, for ``"cautious"``, blocked while a path through known cells exists and
   free only when none does (a goal in unexplored space can be reached, and "unreachable"
   still means unreachable with every unknown cell free);
2. inflated: every cell whose centre lies closer than ``inflation_radius`` metres to a blocked
   cell's centre is blocked too (the exact Euclidean distance transform, :mod:`pbjax.edt`);
3. except that cells within ``inflation_radius`` of the start and goal that are free in step 1
   are kept free, so a robot standing near a wall, or a goal near one, can still be planned.

A grid planner (family ``graph``) that finds no path proves the goal unreachable on that grid;
other planners may fail by chance, and the caller decides how often to retry (see
:attr:`Navigator.complete`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pbjax.ros.grid import Grid

__all__ = ["Navigator", "PlanOutcome", "UNKNOWN_MODES"]

UNKNOWN_MODES = ("blocked", "free", "cautious")


@dataclass(frozen=True)
class PlanOutcome:
    """One planning attempt.

    Attributes:
      ok: a legal path from the robot's cell to the goal's was found.
      reason: why not, when not ok ("" otherwise).
      path_xy: ``float64[N, 2]`` world waypoints (empty when not ok).
      path_cells: ``float64[N, 2]`` the same in cell coordinates ``(row, col)``.
      unknown: how unknown cells counted for this path (``"blocked"`` or ``"free"``).
      seconds: wall time of the whole call (conversion, inflation, planning, checks).
      final: for a failure, whether it proves the goal unreachable (a complete planner found
        nothing, or the goal lies outside the map or in an occupied cell).
    """

    ok: bool
    reason: str = ""
    path_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    path_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    unknown: str = "blocked"
    seconds: float = 0.0
    final: bool = False

    @property
    def length(self) -> float:
        """Path length in metres."""
        if self.path_xy.shape[0] < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.path_xy, axis=0), axis=1).sum())


class Navigator:
    """Plans robot paths on occupancy grids with a registered pbjax planner.

    Args:
      planner: a name of ``pbjax.planners.names()``.
      planner_options: options for ``pbjax.planners.make``. OMPL planners get
        ``simplify=True`` (no zigzags to follow) and, unless ``executor`` or ``workers`` is
        given, a worker pool of one process that this navigator owns: solves run outside the
        calling process, and :meth:`close` stops the worker.
      inflation_radius: metres of clearance the path keeps from blocked cells (>= 0).
      unknown: ``"blocked"``, ``"free"`` or ``"cautious"`` (see the module docstring).
      seed: seed of the planners' keys (each plan folds in its number).
    """

    def __init__(self, planner: str = "astar", planner_options: dict | None = None, *,
                 inflation_radius: float = 0.3, unknown: str = "blocked", seed: int = 0):
        import jax

        from pbjax import planners

        if unknown not in UNKNOWN_MODES:
            raise ValueError(f"unknown: expected one of {UNKNOWN_MODES}, got {unknown!r}")
        if not (isinstance(inflation_radius, (int, float)) and math.isfinite(inflation_radius) and inflation_radius >= 0):
            raise ValueError(f"inflation_radius: expected a finite number of metres >= 0, got {inflation_radius!r}")
        options = dict(planner_options or {})
        info = planners.info(planner)  # KeyError listing the registered names
        self._pool = None
        if info.backend == "ompl":
            options.setdefault("simplify", True)
            if "executor" not in options and "workers" not in options:
                from pbjax.planners._procpool import WorkerPool

                self._pool = WorkerPool(1)  # OMPL's native code runs outside the node's process
                options["executor"] = self._pool
        self.name = planner
        self.options = options
        self.planner = planners.make(planner, **options)
        self.complete = info.family == "graph"
        self.inflation_radius = float(inflation_radius)
        self.unknown = unknown
        self._key = jax.random.key(int(seed))
        self._count = 0

    # ------------------------------------------------------------------ grids
    def planning_occupancy(self, grid: Grid, start_cell, goal_cell, unknown: str) -> np.ndarray:
        """``bool[H, W]`` the grid planned on (steps 1 to 3 of the module docstring)."""
        import jax.numpy as jnp

        from pbjax.edt import distance_transform

        raw = grid.occupancy(unknown)
        occ = raw.copy()
        r = self.inflation_radius / grid.resolution
        if r > 0 and raw.any():
            d = np.asarray(distance_transform(jnp.asarray(raw)[None]))[0]
            occ |= d < r
            rows, cols = np.indices(raw.shape)
            for cell in (start_cell, goal_cell):
                if cell is not None:
                    near = (rows - cell[0]) ** 2 + (cols - cell[1]) ** 2 < r * r
                    occ[near & ~raw] = False
        return occ

    # ------------------------------------------------------------------ planning
    def plan(self, grid: Grid, start_xy, goal_xy) -> PlanOutcome:
        """Plans from ``start_xy`` to ``goal_xy`` (world metres) on ``grid``."""
        t0 = time.perf_counter()
        start = grid.world_to_cell(np.asarray(start_xy, np.float64)[:2])
        goal = grid.world_to_cell(np.asarray(goal_xy, np.float64)[:2])

        def fail(reason, final, unknown="blocked"):
            return PlanOutcome(False, reason, unknown=unknown, seconds=time.perf_counter() - t0, final=final)

        if not grid.inside(goal):
            return fail(f"the goal ({goal_xy[0]:.3f}, {goal_xy[1]:.3f}) lies outside the map", True)
        if not grid.inside(start):
            return fail(f"the robot ({start_xy[0]:.3f}, {start_xy[1]:.3f}) is outside the map", False)
        modes = {"blocked": ("blocked",), "free": ("free",), "cautious": ("blocked", "free")}[self.unknown]
        if self.unknown == "cautious" and not np.any((grid.values != 0) & (grid.values < 100)):
            modes = ("blocked",)  # nothing is unknown: one plan says it all
        out = None
        for unknown in modes:
            out = self._plan_once(grid, start, goal, unknown, t0)
            if out.ok:
                return out
        return out

    def _plan_once(self, grid, start, goal, unknown, t0) -> PlanOutcome:
        import jax

        from pbjax.maps.io.common import problems_on_map
        from pbjax.moves import continuous_path_is_legal, path_is_legal

        def fail(reason, final):
            return PlanOutcome(False, reason, unknown=unknown, seconds=time.perf_counter() - t0, final=final)

        raw = grid.occupancy(unknown)
        if raw[tuple(goal)]:
            return fail(f"the goal cell {tuple(int(v) for v in goal)} is occupied"
                        + (" or unknown" if unknown == "blocked" and grid.values[tuple(goal)] != 100 else ""), True)
        if raw[tuple(start)]:
            return fail(f"the robot's cell {tuple(int(v) for v in start)} is occupied in the map", False)
        occ = self.planning_occupancy(grid, start, goal, unknown)
        problems = problems_on_map(occ, start[None], goal[None], resolution=grid.resolution, family="ros", map_name="ros_map", pad=64)
        key = jax.random.fold_in(self._key, self._count)
        self._count += 1
        result = self.planner.plan(key, problems)
        n = int(np.asarray(result.path_len)[0])
        if n == 0:
            return fail(f"{self.name} found no path", self.complete)
        cells = np.asarray(result.path, np.float64)[0, :n]
        if np.all(cells == np.round(cells)):
            legal = path_is_legal(occ, cells, start=start, movement=self.planner.movement)
        else:
            legal = continuous_path_is_legal(occ, cells, start=start)
        if not legal:
            return fail(f"{self.name} returned a path the reference checker rejects", False)
        if np.linalg.norm(cells[-1] - goal) > 0.5:  # an approximate solution (OMPL) stops short
            return fail(f"{self.name} found no path (its best one ends "
                        f"{np.linalg.norm(cells[-1] - goal) * grid.resolution:.2f} m from the goal)", self.complete)
        xy = grid.cell_to_world(cells)
        return PlanOutcome(True, "", xy, cells, unknown, time.perf_counter() - t0)

    def path_blocked(self, grid: Grid, outcome: PlanOutcome, index: int, robot_xy, goal_xy) -> bool:
        """Whether the rest of ``outcome``'s path, from waypoint ``index``, crosses a blocked
        cell of ``grid`` (planned as :meth:`plan` would plan it from ``robot_xy``)."""
        from pbjax.moves import continuous_path_is_legal

        cells = outcome.path_cells[max(0, int(index)):]
        if cells.shape[0] == 0:
            return False
        start = grid.world_to_cell(np.asarray(robot_xy, np.float64)[:2])
        goal = grid.world_to_cell(np.asarray(goal_xy, np.float64)[:2])
        if not (grid.inside(start) and grid.inside(goal)):
            return True
        occ = self.planning_occupancy(grid, start, goal, outcome.unknown)
        return not continuous_path_is_legal(occ, cells)

    def close(self) -> None:
        """Stops the OMPL worker process this navigator started (if any)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

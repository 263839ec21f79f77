"""The browser viewer behind ``pbjax view``: a small JSON API on the standard library's HTTP server.

A person opens the page (``static/index.html``, plain HTML and JavaScript, nothing fetched from
elsewhere), picks a generated map family and seed or a map file from the data folder, one or
two planners from the registry with their options, clicks a start and a goal, and runs: the
server plans the problem with ``trace=True`` where the planner has the option, computes the
nine metrics with :func:`pbjax.eval.metrics`, and the page plays the search and draws the path.

The server binds 127.0.0.1 only. API (JSON in, JSON out; errors are ``{"error": message}``
with status 400):

- ``GET /api/config``: map families, the map files of the data folder, and the 2D planners
  with their options and defaults;
- ``POST /api/map`` ``{"family", "seed", "size"}`` or ``{"file"}``: loads a map; returns its
  ``id``, ``shape``, ``occupancy`` (a string of ``0``/``1`` per cell, row-major), and a
  suggested ``start`` / ``goal``;
- ``POST /api/plan`` ``{"map", "start", "goal", "planner", "options", "seed"}``: plans; returns
  the path, the trace, the nine metrics and the expansion count; a blocked or outside start /
  goal is refused with a message naming it.

:func:`plan_problem` and :func:`load_map` are the same steps without HTTP (``pbjax show`` uses them).
"""

from __future__ import annotations

import inspect
import json
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["ViewerServer", "serve", "load_map", "plan_problem", "planner_catalog", "map_files", "METRIC_NAMES"]

STATIC = Path(__file__).resolve().parent / "static"
FAMILIES = ("uniform", "block", "house")
#: The nine metrics of DESIGN.md §5, in the order the page shows them.
METRIC_NAMES = ("success", "path_length", "distance_left", "time", "path_deviation", "search_space", "max_memory",
                "obstacle_clearance", "smoothness")
_HIDDEN_OPTIONS = {"movement", "trace", "checkpoint", "config"}
_MAP_SUFFIXES = (".map", ".yaml", ".json")
_MAX_SIZE = 1024


class RequestError(ValueError):
    """A bad request: answered with status 400 and the message."""


def planner_catalog() -> list:
    """The registered planners that plan 2D maps: name, family, description and their options
    with JSON-representable defaults (the movement model and checkpoints are left out)."""
    from pbjax import planners

    out = []
    for name in planners.names():
        info = planners.info(name)
        if 2 not in info.dims:
            continue
        opts = {}
        try:
            params = inspect.signature(info.factory).parameters
        except (TypeError, ValueError):
            params = {}
        for p in params.values():
            if p.name in _HIDDEN_OPTIONS or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            d = None if p.default is inspect.Parameter.empty else p.default
            if d is None or isinstance(d, (bool, int, float, str)):
                opts[p.name] = d
        out.append({"name": name, "family": info.family, "backend": info.backend, "description": info.description,
                    "options": opts, "trace": "trace" in params})
    return out


def map_files(data: Optional[Path]) -> list:
    """Paths (relative to ``data``) of the 2D map files there: MovingAI ``.map``, ROS map_server
    ``.yaml`` and HouseExpo ``.json``."""
    if data is None or not Path(data).is_dir():
        return []
    data = Path(data)
    found = []
    for p in sorted(data.rglob("*")):
        if p.is_file() and p.suffix in _MAP_SUFFIXES and not p.name.startswith("."):
            rel = p.relative_to(data).as_posix()
            if p.suffix == ".json" and not rel.startswith("houseexpo/"):
                continue
            found.append(rel)
    return found


def _int(body: dict, key: str, lo: int, hi: int, default=None) -> int:
    v = body.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v or not lo <= int(v) <= hi:
        raise RequestError(f"{key}: must be an integer from {lo} to {hi}, got {v!r}")
    return int(v)


def load_map(spec: dict, data: Optional[Path] = None):
    """The :class:`pbjax.Problems` (a batch of one) for a map request: ``{"family", "seed",
    "size"}`` (a generated map with its start/goal) or ``{"file"}`` (relative to ``data``; the
    scenario's first problem, or a sampled solvable pair for maps without scenarios).

    Raises:
      RequestError (a ValueError): a bad family, seed, size or file, naming it.
    """
    import jax

    from pbjax import maps

    if spec.get("file"):
        if data is None:
            raise RequestError("file: no data folder is set (pbjax view --data DIR)")
        root = Path(data).resolve()
        path = (root / str(spec["file"])).resolve()
        if root not in path.parents or not path.is_file() or path.suffix not in _MAP_SUFFIXES:
            raise RequestError(f"file: {spec['file']!r} is not a map file of the data folder")
        from pbjax.cli import _load_any

        problems, _ = _load_any(path, n=1, seed=_int(spec, "seed", 0, 2**31 - 1, 0))
        return problems[0]
    family = spec.get("family")
    if family not in FAMILIES:
        raise RequestError(f"family: must be one of {', '.join(FAMILIES)}, got {family!r}")
    seed = _int(spec, "seed", 0, 2**31 - 1, 0)
    size = _int(spec, "size", 8, _MAX_SIZE, 64)
    return maps.generate(family, jax.random.key(seed), 1, shape=(size, size))


def _cell(value, name: str, problems) -> np.ndarray:
    ext = np.asarray(problems.extent[0])
    if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                          for v in value)):
        raise RequestError(f"{name}: must be a cell [row, col], got {value!r}")
    c = np.asarray(value, np.int32)
    if not (0 <= c[0] < ext[0] and 0 <= c[1] < ext[1]):
        raise RequestError(f"{name}: cell ({c[0]}, {c[1]}) is outside the map ({ext[0]} x {ext[1]} cells)")
    if bool(np.asarray(problems.map_of(0))[c[0], c[1]]):
        raise RequestError(f"{name}: cell ({c[0]}, {c[1]}) is blocked; pick a free cell")
    return c


def make_planner(name: str, options: Optional[dict] = None, *, trace: bool = True):
    """``pbjax.planners.make(name, **options)``, with ``trace=True`` added where the planner
    takes it (and ``trace`` is asked for). Returns ``(planner, traced)``."""
    from pbjax import planners

    options = dict(options or {})
    try:
        info = planners.info(name)
    except KeyError as e:
        raise RequestError(f"planner: {e.args[0]}") from None
    takes = "trace" in inspect.signature(info.factory).parameters
    if trace and takes:
        options["trace"] = True
    try:
        return planners.make(name, **options), trace and takes
    except (TypeError, ValueError, FileNotFoundError) as e:
        raise RequestError(f"planner {name!r}: {e}") from None


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def plan_problem(problems, planner_name: str, options: Optional[dict] = None, *, start=None, goal=None, seed: int = 0) -> dict:
    """Plans problem 0 of ``problems`` (with ``start`` / ``goal`` in place of its own, when
    given) and returns what the page shows: ``path`` (waypoints), ``trace`` (``{"kind": "cells",
    "steps": [...], "n_steps"}``, ``{"kind": "points", "points", "parent"}`` or ``{"kind":
    "none"}``), ``metrics`` (the nine, from :func:`pbjax.eval.metrics`; NaN and inf as None),
    ``expansions`` and ``seconds``. Also returns the ``result`` and ``problems`` it used
    (Python objects, left out of the JSON answer).

    Time is the second of two calls (the first compiles); max memory is the compiled kernel's
    memory analysis for one problem where the planner has one (the grid planners), else NaN.
    """
    import jax
    import jax.numpy as jnp

    from pbjax.eval import metrics as eval_metrics
    from pbjax.planners import movement_of
    from pbjax.timing import timed

    if start is not None or goal is not None:
        s = _cell(list(start) if start is not None else np.asarray(problems.start[0]).tolist(), "start", problems)
        g = _cell(list(goal) if goal is not None else np.asarray(problems.goal[0]).tolist(), "goal", problems)
        problems = problems.replace(start=jnp.asarray(s[None]), goal=jnp.asarray(g[None]),
                                    optimal=jnp.full((1,), jnp.nan, jnp.float32))
    planner, traced = make_planner(planner_name, options)
    key = jax.random.key(int(seed))
    try:
        result, first = timed(planner.plan, key, problems)
        result, seconds = timed(planner.plan, key, problems)
    except (ValueError, TypeError, FileNotFoundError, RuntimeError) as e:
        raise RequestError(f"planner {planner_name!r}: {e}") from None
    mem = float("nan")
    if hasattr(planner, "problem_memory_mb"):
        try:
            mem = float(planner.problem_memory_mb(problems)[0])
        except Exception:  # a planner without an analysable kernel: NaN, as the benchmark reports
            mem = float("nan")
    m = eval_metrics(problems, result, movement=movement_of(planner), time_s=seconds, memory_mb=mem)
    metrics = {k: (bool(np.asarray(m[k])[0]) if k == "success" else _finite(np.asarray(m[k])[0])) for k in METRIC_NAMES}
    n = int(np.asarray(result.path_len[0]))
    path = np.asarray(result.path[0, :n], np.float64).round(4).tolist()
    from pbjax.viz.animate import search_trace

    tr = search_trace(problems, 0, result)
    if tr[0] == "cells":
        ext = [int(e) for e in np.asarray(problems.extent[0])]
        steps = tr[1][: ext[0], : ext[1]]
        trace = {"kind": "cells", "steps": steps.reshape(-1).tolist(), "n_steps": int(steps.max()) + 1 if steps.size else 0,
                 "ordered": bool(traced)}
    elif tr[0] == "points":
        trace = {"kind": "points", "points": np.asarray(tr[1]).round(4).tolist(),
                 "parent": None if tr[2] is None else np.asarray(tr[2]).tolist(), "n_steps": len(tr[1])}
    else:
        trace = {"kind": "none", "n_steps": 0}
    return {"planner": planner_name, "path": path, "trace": trace, "metrics": metrics,
            "expansions": int(np.asarray(result.expansions[0])), "seconds": seconds, "first_call_seconds": first,
            "start": np.asarray(problems.start[0]).tolist(), "goal": np.asarray(problems.goal[0]).tolist(),
            "result": result, "problems": problems}


class _State:
    """The server's maps (by id) and a lock that runs one plan at a time."""

    def __init__(self, data: Optional[Path]):
        self.data = None if data is None else Path(data)
        self.maps: dict = {}
        self.lock = threading.Lock()
        self.next_id = 0

    def add_map(self, problems) -> str:
        with self.lock:
            self.next_id += 1
            mid = f"m{self.next_id}"
            self.maps[mid] = problems
            while len(self.maps) > 32:  # keep the last few
                self.maps.pop(next(iter(self.maps)))
        return mid


def _handler(state: _State):
    class Handler(BaseHTTPRequestHandler):
        server_version = "pbjax-view"

        def log_message(self, fmt, *args):  # quiet: the CLI prints its own line
            pass

        def _send(self, code: int, body: bytes, ctype: str):
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code: int, obj):
            self._send(code, json.dumps(obj, allow_nan=False).encode(), "application/json")

        def do_GET(self):
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                path = "/static/index.html"
            if path == "/api/config":
                self._json(200, {"families": list(FAMILIES), "files": map_files(state.data), "planners": planner_catalog(),
                                 "metrics": list(METRIC_NAMES)})
                return
            if path.startswith("/static/"):
                name = path[len("/static/"):]
                f = STATIC / name
                if "/" not in name and f.is_file():
                    ctype = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                             ".css": "text/css; charset=utf-8"}.get(f.suffix, "application/octet-stream")
                    self._send(200, f.read_bytes(), ctype)
                    return
            self._json(404, {"error": f"not found: {path}"})

        def do_POST(self):
            try:
                n = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(n) or b"{}")
                if not isinstance(body, dict):
                    raise RequestError("request: expected a JSON object")
                if self.path == "/api/map":
                    with state.lock:
                        problems = load_map(body, state.data)
                    mid = state.add_map(problems)
                    occ = np.asarray(problems.map_of(0))
                    ext = [int(e) for e in np.asarray(problems.extent[0])]
                    occ = occ[: ext[0], : ext[1]]
                    self._json(200, {"id": mid, "shape": ext, "occupancy": "".join("1" if v else "0" for v in occ.reshape(-1)),
                                     "start": np.asarray(problems.start[0]).tolist(), "goal": np.asarray(problems.goal[0]).tolist(),
                                     "name": f"{problems.family_of(0)} {problems.map_name_of(0)}".strip()})
                elif self.path == "/api/plan":
                    problems = state.maps.get(body.get("map"))
                    if problems is None:
                        raise RequestError(f"map: unknown map id {body.get('map')!r}; load a map first")
                    opts = body.get("options") or {}
                    if not isinstance(opts, dict):
                        raise RequestError("options: expected a JSON object of planner options")
                    with state.lock:
                        t0 = time.perf_counter()
                        out = plan_problem(problems, str(body.get("planner")), opts, start=body.get("start"), goal=body.get("goal"),
                                           seed=_int(body, "seed", 0, 2**31 - 1, 0))
                        out["request_seconds"] = time.perf_counter() - t0
                    out.pop("result")
                    out.pop("problems")
                    self._json(200, out)
                else:
                    self._json(404, {"error": f"not found: {self.path}"})
            except (RequestError, json.JSONDecodeError) as e:
                self._json(400, {"error": str(e)})
            except (ValueError, TypeError, KeyError, FileNotFoundError) as e:
                self._json(400, {"error": str(e.args[0] if isinstance(e, KeyError) and e.args else e)})

    return Handler


class ViewerServer:
    """The viewer's HTTP server on ``127.0.0.1:port`` (0 = a free port), run in a thread.

    ``with ViewerServer() as srv: srv.url`` starts and stops it; :meth:`serve_forever` runs it
    in the calling thread instead.
    """

    def __init__(self, port: int = 0, data: Optional[Path] = None, host: str = "127.0.0.1"):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"host: the viewer binds the local machine only (127.0.0.1), got {host!r}")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port: must be an integer from 0 to 65535, got {port!r}")
        self.httpd = ThreadingHTTPServer((host, port), _handler(_State(data)))
        self.httpd.daemon_threads = True
        self._thread = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> "ViewerServer":
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="pbjax-view", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        try:
            self.httpd.serve_forever()
        finally:
            self.httpd.server_close()

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def serve(port: int = 8765, data: Optional[Path] = None) -> None:
    """Runs the viewer on ``http://127.0.0.1:port/`` until interrupted."""
    srv = ViewerServer(port, data)
    print(f"pbjax viewer on {srv.url} (Ctrl+C stops it)", flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass

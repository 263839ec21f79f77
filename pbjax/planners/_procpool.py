"""A process pool for the OMPL side path: workers that never run the user's script and die with their parent.

:class:`WorkerPool` is a :class:`concurrent.futures.Executor` over ``n`` worker processes,
each started as ``python -c <bootstrap>`` and fed tasks (pickled ``(fn, args, kwargs)``) over
a pair of pipes, one task at a time. Compared with ``ProcessPoolExecutor``:

- The worker's ``__main__`` is the bootstrap, not the user's script, so a script that plans
  at top level without ``if __name__ == "__main__":`` works (``spawn`` re-imports the main
  module in every child, which re-runs such a script there). Nothing is forked, so the
  parent's JAX threads are not copied mid-flight either.
- No ``multiprocessing`` machinery: no resource tracker process, no semaphores.
- A worker exits when its parent dies, however it dies: on Linux it asks the kernel for
  ``SIGKILL`` on its parent's death (``prctl(PR_SET_PDEATHSIG)``, requested only when the
  pool is created from the parent's main thread, since the signal follows the creating
  thread), and everywhere a watchdog thread polls ``os.getppid()`` every
  :data:`WATCHDOG_S` seconds. Workers ignore ``SIGINT`` (a terminal's Ctrl-C goes to the
  whole process group; the parent decides what to stop).
- The worker does not import JAX: the ``pbjax`` and ``pbjax.planners`` packages are entered
  in the worker's ``sys.modules`` as *lazy* packages whose ``__init__`` runs only when code
  asks for a name the package itself defines (``pbjax.make_problems``), so importing
  ``pbjax.planners._ompl_worker`` loads numpy, the grid geometry and OMPL only.

Tasks and results must pickle; functions are pickled by reference, so they must live in an
importable module (a function defined in the main script or a notebook cannot be loaded by
the worker, which says so). The worker's ``sys.path`` is the parent's at pool creation.

If a worker dies while running a task, that task fails with :class:`BrokenWorkerPool`, the
pool kills its other workers and fails the tasks still queued, like ``BrokenProcessPool``.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import importlib.machinery
import json
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import traceback
import types
from typing import Optional

__all__ = ["BrokenWorkerPool", "WorkerPool", "WATCHDOG_S"]

WATCHDOG_S = 0.2  # how often a worker checks that its parent is still alive
_HEADER = struct.Struct("<Q")  # message length in bytes, then the pickle
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


class BrokenWorkerPool(cf.BrokenExecutor):
    """A worker process died (or the pool was killed) while tasks were pending."""


# ----------------------------------------------------------------------------- framing
def _send(f, payload: bytes) -> None:
    f.write(_HEADER.pack(len(payload)))
    f.write(payload)
    f.flush()


def _recv(f) -> Optional[bytes]:
    """One message, or None at end of file (the other side closed the pipe or died)."""
    head = f.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (n,) = _HEADER.unpack(head)
    body = f.read(n)
    if len(body) < n:
        return None
    return body


# ----------------------------------------------------------------------------- parent side
class _Worker:
    def __init__(self, proc: subprocess.Popen, to_worker, from_worker):
        self.proc = proc
        self.to_worker = to_worker
        self.from_worker = from_worker

    def close(self) -> None:
        for f in (self.to_worker, self.from_worker):
            try:
                f.close()
            except OSError:
                pass


_BOOTSTRAP = (
    "import sys, importlib.util as u\n"
    "s = u.spec_from_file_location('pbjax.planners._procpool', sys.argv[1])\n"
    "m = u.module_from_spec(s); sys.modules[s.name] = m; s.loader.exec_module(m)\n"
    "m._worker_main(sys.argv[2:])\n"
)


class WorkerPool(cf.Executor):
    """``concurrent.futures`` executor over ``max_workers`` worker processes (see module docstring).

    Args:
      max_workers: number of worker processes, started at construction.
      env: extra environment variables for the workers.
    """

    def __init__(self, max_workers: int, env: Optional[dict] = None):
        if not isinstance(max_workers, int) or max_workers < 1:
            raise ValueError(f"max_workers must be a positive int, got {max_workers!r}")
        self._tasks: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.RLock()  # re-entrant: kill() may run from a signal handler in submit()
        self._shutdown = False
        self._broken: Optional[str] = None
        self._workers: list = []
        self._threads: list = []
        pdeathsig = threading.current_thread() is threading.main_thread() and sys.platform.startswith("linux")
        try:
            for _ in range(max_workers):
                w = self._start_worker(pdeathsig, env)
                self._workers.append(w)
                t = threading.Thread(target=self._feed, args=(w,), name=f"pbjax-worker-{w.proc.pid}", daemon=True)
                self._threads.append(t)
                t.start()
        except BaseException:
            self.kill()
            raise

    @property
    def pids(self) -> list:
        """Process ids of the workers."""
        return [w.proc.pid for w in self._workers]

    @staticmethod
    def _start_worker(pdeathsig: bool, env: Optional[dict]) -> _Worker:
        task_r, task_w = os.pipe()
        res_r, res_w = os.pipe()
        args = [
            sys.executable,
            "-c",
            _BOOTSTRAP,
            os.path.abspath(__file__),
            json.dumps({"parent": os.getpid(), "tasks": task_r, "results": res_w, "pdeathsig": pdeathsig, "sys_path": list(sys.path)}),
        ]
        try:
            proc = subprocess.Popen(args, pass_fds=(task_r, res_w), stdin=subprocess.DEVNULL, env=None if env is None else {**os.environ, **env})
        finally:
            os.close(task_r)
            os.close(res_w)
        return _Worker(proc, os.fdopen(task_w, "wb"), os.fdopen(res_r, "rb"))

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        with self._lock:
            if self._broken:
                raise BrokenWorkerPool(self._broken)
            if self._shutdown:
                raise RuntimeError("cannot submit to a WorkerPool after shutdown")
            fut: cf.Future = cf.Future()
            self._tasks.put((fut, fn, args, kwargs))
            return fut

    def _feed(self, w: _Worker) -> None:
        """Parent-side thread of one worker: send it the next task, wait for its result."""
        try:
            while True:
                item = self._tasks.get()
                if item is None:
                    return
                fut, fn, args, kwargs = item
                if not fut.set_running_or_notify_cancel():
                    continue
                try:
                    payload = pickle.dumps((fn, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
                except BaseException as e:  # noqa: BLE001 - the caller's problem, reported on its future
                    fut.set_exception(e)
                    continue
                try:
                    _send(w.to_worker, payload)
                    reply = _recv(w.from_worker)
                except (OSError, ValueError):
                    reply = None
                if reply is None:
                    err = self._worker_died(w, getattr(fn, "__name__", repr(fn)))
                    fut.set_exception(err)
                    return
                try:
                    kind, value, tb = pickle.loads(reply)
                except BaseException as e:  # noqa: BLE001 - e.g. an exception class the parent cannot import
                    kind, value, tb = "err", RuntimeError(f"the worker's reply could not be unpickled: {type(e).__name__}: {e}"), None
                if kind == "ok":
                    fut.set_result(value)
                else:
                    if tb:
                        value.__cause__ = _RemoteTraceback(tb)
                    fut.set_exception(value)
        finally:
            w.close()
            if w.proc.poll() is None:
                try:
                    w.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    w.proc.kill()
                    w.proc.wait()

    def _worker_died(self, w: _Worker, what: str) -> BrokenWorkerPool:
        try:
            code = w.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            code = None
        with self._lock:
            killed = self._broken
            if not killed:
                self._broken = f"worker process {w.proc.pid} exited (code {code}) while running {what}; the pool is broken"
            msg = self._broken
        if not killed:
            self._fail_all(msg)
        return BrokenWorkerPool(msg)

    def _fail_all(self, msg: str) -> None:
        """Kills every worker and fails the queued tasks (a worker died, or :meth:`kill`)."""
        for w in self._workers:
            if w.proc.poll() is None:
                try:
                    w.proc.kill()
                except OSError:
                    pass
        while True:
            try:
                item = self._tasks.get_nowait()
            except queue.Empty:
                break
            if item is not None and item[0].set_running_or_notify_cancel():
                item[0].set_exception(BrokenWorkerPool(msg))
        for _ in self._threads:
            self._tasks.put(None)

    def kill(self) -> None:
        """Kills the workers now (``SIGKILL``); running and queued tasks fail with :class:`BrokenWorkerPool`."""
        with self._lock:
            self._shutdown = True
            first = not self._broken
            if first:
                self._broken = "the pool was killed"
        if first:
            self._fail_all("the pool was killed")
        for w in self._workers:
            try:
                w.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            already = self._shutdown
            self._shutdown = True
        if cancel_futures:
            while True:
                try:
                    item = self._tasks.get_nowait()
                except queue.Empty:
                    break
                if item is not None:
                    item[0].cancel()
        if not already:
            for _ in self._threads:
                self._tasks.put(None)
        if wait:
            for t in self._threads:
                t.join()

    @property
    def broken(self) -> bool:
        """Whether a worker died or the pool was killed."""
        return bool(self._broken)


class _RemoteTraceback(Exception):
    def __init__(self, tb: str):
        super().__init__(tb)
        self.tb = tb

    def __str__(self):
        return f'\n"""\n{self.tb}"""'


# ----------------------------------------------------------------------------- worker side
def _lazy_package(name: str, directory: str) -> types.ModuleType:
    """A package module whose ``__init__.py`` runs on the first request for a name it defines.

    Submodules import through ``__path__`` without running it; ``from pkg import name`` of a
    name that is not a loaded submodule runs it (once) and returns the name.
    """
    init = os.path.join(directory, "__init__.py")
    mod = types.ModuleType(name)
    spec = importlib.machinery.ModuleSpec(name, None, origin=init, is_package=True)
    spec.submodule_search_locations = [directory]
    mod.__spec__ = spec
    mod.__path__ = [directory]
    mod.__file__ = init
    mod.__package__ = name

    def __getattr__(attr: str):
        if attr.startswith("__") or "__getattr__" not in mod.__dict__:
            raise AttributeError(f"module {name!r} has no attribute {attr!r}")
        del mod.__dict__["__getattr__"]
        with open(init, encoding="utf-8") as f:
            code = compile(f.read(), init, "exec")
        exec(code, mod.__dict__)  # the package's own __init__, now, in this module object
        try:
            return mod.__dict__[attr]
        except KeyError:
            raise AttributeError(f"module {name!r} has no attribute {attr!r}") from None

    mod.__getattr__ = __getattr__
    return mod


def _install_lazy_parents() -> None:
    """Enters the packages above this module (``pbjax``, ``pbjax.planners``) as lazy packages."""
    parts = __name__.split(".")[:-1]
    directory = os.path.dirname(os.path.abspath(__file__))
    dirs = []
    for _ in parts:
        dirs.append(directory)
        directory = os.path.dirname(directory)
    dirs.reverse()
    parent = None
    for i, d in enumerate(dirs):
        name = ".".join(parts[: i + 1])
        if name not in sys.modules:
            sys.modules[name] = _lazy_package(name, d)
        if parent is not None:
            setattr(parent, parts[i], sys.modules[name])
        parent = sys.modules[name]
    setattr(parent, __name__.rsplit(".", 1)[1], sys.modules[__name__])


def _die_with_parent(parent: int, pdeathsig: bool) -> None:
    if pdeathsig:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the watchdog below still ends the worker
    if os.getppid() != parent:  # the parent died before the request above took effect
        os._exit(1)

    def watchdog():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            threading.Event().wait(WATCHDOG_S)

    threading.Thread(target=watchdog, name="pbjax-parent-watchdog", daemon=True).start()


def _worker_main(argv: list) -> None:
    """Entry point of a worker process: serve tasks until the task pipe closes."""
    opts = json.loads(argv[0])
    _die_with_parent(int(opts["parent"]), bool(opts["pdeathsig"]))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.path[:] = opts["sys_path"]
    _install_lazy_parents()
    tasks = os.fdopen(opts["tasks"], "rb")
    results = os.fdopen(opts["results"], "wb")
    while True:
        msg = _recv(tasks)
        if msg is None:
            return
        try:
            fn, args, kwargs = pickle.loads(msg)
        except BaseException as e:  # noqa: BLE001 - reported to the parent
            err = RuntimeError(
                f"the task could not be loaded in the worker process ({type(e).__name__}: {e}); functions and classes sent to "
                "the workers must be importable from a module (not defined in the main script or a notebook)"
            )
            reply = ("err", err, traceback.format_exc())
        else:
            try:
                reply = ("ok", fn(*args, **kwargs), None)
            except BaseException as e:  # noqa: BLE001 - reported to the parent
                reply = ("err", e, traceback.format_exc())
            del fn, args, kwargs
        try:
            data = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as e:  # noqa: BLE001 - an unpicklable result or exception
            data = pickle.dumps(("err", RuntimeError(f"the worker's reply could not be pickled: {type(e).__name__}: {e}"), traceback.format_exc()))
        del reply
        _send(results, data)

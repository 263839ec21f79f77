"""Start a private ``rosmaster`` and ROS processes, and stop all of them: a small ``roslaunch``.

:class:`Launch` starts ``rosmaster --core -p PORT`` on 127.0.0.1 (a free port unless given),
with ``ROS_MASTER_URI``, ``ROS_IP`` and a private ``ROS_HOME`` / ``ROS_LOG_DIR`` in the
environment of every process it starts, so nothing reaches another master or writes to
``~/.ros``. Every process runs in its own process group, its output (stdout and stderr merged)
is collected line by line, and :meth:`Launch.close` (also on leaving the ``with`` block, error
or not) sends each group ``SIGINT``, then ``SIGKILL`` to whatever is left. Used by the tests,
``benchmarks/ros_latency.py`` and the README picture; it needs ROS only in the processes it starts.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import xmlrpc.client
from pathlib import Path

__all__ = ["Launch", "Process", "free_port", "pbjax_command"]

HOST = "127.0.0.1"


def free_port(host: str = HOST) -> int:
    """A TCP port that is free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def pbjax_command(*args: str) -> list:
    """``[python, -m, pbjax.cli, *args]`` with this interpreter."""
    return [sys.executable, "-m", "pbjax.cli", *args]


class Process:
    """A started process: its ``Popen``, a name and the lines it has printed so far."""

    def __init__(self, name: str, argv: list, env: dict, cwd=None):
        self.name = name
        self.argv = list(argv)
        self.lines: list = []
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(argv, env=env, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, start_new_session=True, text=True, bufsize=1)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_for(self, pattern: str, timeout: float, *, start: int = 0) -> tuple:
        """Waits until a line from number ``start`` on matches the regular expression ``pattern``.

        Returns:
          ``(index, line)`` of the first match.

        Raises:
          TimeoutError: none within ``timeout`` seconds, or the process ended first (the message
            holds its last lines).
        """
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = start
        with self._cond:
            while True:
                while i < len(self.lines):
                    if rx.search(self.lines[i]):
                        return i, self.lines[i]
                    i += 1
                left = deadline - time.monotonic()
                ended = self.popen.poll() is not None and not self._reader.is_alive()
                if left <= 0 or ended:
                    tail = "\n".join(self.lines[-30:])
                    why = f"exited with {self.popen.returncode}" if ended else f"no line matched within {timeout:g} s"
                    raise TimeoutError(f"{self.name}: {why} (waiting for /{pattern}/); last lines:\n{tail}")
                self._cond.wait(min(left, 0.2))

    def stop(self, grace: float = 5.0) -> None:
        """``SIGINT`` to the process group, then ``SIGKILL`` after ``grace`` seconds."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                pass
        try:  # the group may hold children (OMPL workers, rostopic) even after the leader exited
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            self.popen.wait(grace)
        except subprocess.TimeoutExpired:
            pass
        self._reader.join(1.0)


class Launch:
    """A private rosmaster on 127.0.0.1 and the processes started against it.

    Args:
      workdir: folder for ``ROS_HOME`` / ``ROS_LOG_DIR`` (default: a new temporary folder).
      port: the master's port (default: a free one).
      env: extra environment variables for every process.
    """

    def __init__(self, workdir=None, *, port: int | None = None, env: dict | None = None):
        self.workdir = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="pbjax-ros-"))
        self.port = int(port) if port is not None else free_port()
        self.uri = f"http://{HOST}:{self.port}"
        home = self.workdir / "ros_home"
        home.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ)
        self.env.update(ROS_MASTER_URI=self.uri, ROS_IP=HOST, ROS_HOSTNAME=HOST, ROS_HOME=str(home),
                        ROS_LOG_DIR=str(home / "log"), PYTHONUNBUFFERED="1")
        self.env.pop("ROS_NAMESPACE", None)
        if env:
            self.env.update(env)
        self.processes: list = []
        self.master = None

    def __enter__(self) -> "Launch":
        self.start_master()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start_master(self, timeout: float = 20.0) -> Process:
        """Starts ``rosmaster --core -p PORT`` and waits until it answers."""
        self.master = self.spawn("rosmaster", ["rosmaster", "--core", "-p", str(self.port)])
        proxy = xmlrpc.client.ServerProxy(self.uri)
        deadline = time.monotonic() + timeout
        while True:
            try:
                proxy.getSystemState("/pbjax_launch")
                return self.master
            except OSError:
                if self.master.popen.poll() is not None or time.monotonic() > deadline:
                    raise TimeoutError(f"rosmaster on port {self.port} did not start:\n{self.master.output}") from None
                time.sleep(0.1)

    def spawn(self, name: str, argv: list, cwd=None) -> Process:
        """Starts ``argv`` in its own process group with this launch's environment."""
        p = Process(name, argv, self.env, cwd=cwd)
        self.processes.append(p)
        return p

    # ------------------------------------------------------------------ master queries (XML-RPC)
    def _master(self):
        return xmlrpc.client.ServerProxy(self.uri)

    def set_param(self, name: str, value) -> None:
        code, msg, _ = self._master().setParam("/pbjax_launch", name, value)
        if code != 1:
            raise RuntimeError(f"setParam {name}: {msg}")

    def subscribers(self, topic: str) -> list:
        """Node names subscribed to ``topic`` now."""
        _, _, (pubs, subs, _) = self._master().getSystemState("/pbjax_launch")
        return next((nodes for t, nodes in subs if t == topic), [])

    def wait_subscribed(self, topic: str, node: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while node not in self.subscribers(topic):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{node} did not subscribe to {topic} within {timeout:g} s")
            time.sleep(0.1)

    # ------------------------------------------------------------------ command-line tools
    def publish_goal(self, x: float, y: float, frame: str = "map") -> Process:
        """``rostopic pub -1 /move_base_simple/goal`` a goal (the command the README shows)."""
        msg = f"{{header: {{frame_id: {frame}}}, pose: {{position: {{x: {x!r}, y: {y!r}}}, orientation: {{w: 1.0}}}}}}"
        return self.spawn("rostopic pub goal", ["rostopic", "pub", "-1", "/move_base_simple/goal",
                                                "geometry_msgs/PoseStamped", msg])

    def close(self) -> None:
        """Stops every process started here, newest first, the master last."""
        for p in reversed(self.processes):
            p.stop()

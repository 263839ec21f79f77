"""The one place pbjax imports ROS 1 (``rospy`` and the message packages).

Debian's ROS 1 packages install ``rospy`` and the messages for the system ``python3`` under
``/usr/lib/python3/dist-packages``. The project's virtual environment does not see that folder,
so :func:`load` appends it (or the folders of ``$PBJAX_ROS_PYTHONPATH``, ``:``-separated) to the
*end* of ``sys.path`` when a plain import fails: the environment's own numpy, yaml etc. keep
precedence. Nothing here runs on ``import pbjax``; the ROS nodes call :func:`load` when started.
"""

from __future__ import annotations

import os
import sys
import types

__all__ = ["RosUnavailable", "INSTALL_HINT", "DEBIAN_PACKAGES", "load", "available", "why_unavailable"]

#: The Debian packages the nodes need.
DEBIAN_PACKAGES = ("ros-core", "python3-rospy", "python3-nav-msgs", "python3-geometry-msgs", "python3-sensor-msgs")
INSTALL_HINT = "apt-get update && apt-get install -y " + " ".join(DEBIAN_PACKAGES)
_DEFAULT_FOLDERS = ("/usr/lib/python3/dist-packages",)


class RosUnavailable(ImportError):
    """ROS 1 (rospy and the nav/geometry/sensor/std message packages) cannot be imported."""


def _folders() -> list:
    env = os.environ.get("PBJAX_ROS_PYTHONPATH")
    if env:
        return [f for f in env.split(os.pathsep) if f]
    return list(_DEFAULT_FOLDERS)


def _import_all() -> types.SimpleNamespace:
    import rospy
    from geometry_msgs import msg as geometry_msgs
    from nav_msgs import msg as nav_msgs
    from sensor_msgs import msg as sensor_msgs
    from std_msgs import msg as std_msgs

    return types.SimpleNamespace(rospy=rospy, nav_msgs=nav_msgs, geometry_msgs=geometry_msgs,
                                 sensor_msgs=sensor_msgs, std_msgs=std_msgs)


_CACHE: dict = {}


def load() -> types.SimpleNamespace:
    """Imports rospy and the message modules; returns them as attributes.

    Returns:
      A namespace with ``rospy``, ``nav_msgs``, ``geometry_msgs``, ``sensor_msgs`` and
      ``std_msgs`` (the ``msg`` submodules of the message packages).

    Raises:
      RosUnavailable: the imports fail with and without the Debian folder on ``sys.path``; the
        message names the missing module and the Debian packages to install.
    """
    if "ns" in _CACHE:
        return _CACHE["ns"]
    try:
        ns = _import_all()
    except ImportError:
        for f in _folders():
            if os.path.isdir(f) and f not in sys.path:
                sys.path.append(f)
        try:
            ns = _import_all()
        except ImportError as e:
            raise RosUnavailable(
                f"ROS 1 is not importable ({e}); searched sys.path plus {_folders()} "
                f"(set $PBJAX_ROS_PYTHONPATH to override). On Debian/Ubuntu install it with: {INSTALL_HINT}"
            ) from None
    _CACHE["ns"] = ns
    return ns


def why_unavailable() -> str | None:
    """None when :func:`load` works and ``rosmaster`` is on ``$PATH``, else the reason (with the
    install command)."""
    import shutil

    try:
        load()
    except RosUnavailable as e:
        return str(e)
    if shutil.which("rosmaster") is None:
        return f"rosmaster is not on $PATH. On Debian/Ubuntu install it with: {INSTALL_HINT}"
    return None


def available() -> bool:
    """Whether ROS 1 can be used here (see :func:`why_unavailable`)."""
    return why_unavailable() is None

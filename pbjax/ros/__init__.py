"""ROS 1 nodes: a planner node that drives a robot with any pbjax planner, and a simulator.

``pbjax ros plan`` and ``pbjax ros sim`` (:mod:`pbjax.ros.cli`) start them. ROS itself
(``rospy`` and the message packages) is imported only when a node starts, through
:mod:`pbjax.ros._rospy`; importing this package, :mod:`pbjax.ros.grid`,
:mod:`pbjax.ros.follower`, :mod:`pbjax.ros.navigation` or :mod:`pbjax.ros.sim` needs no ROS.
"""

__all__ = []

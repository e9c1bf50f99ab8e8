"""A trivial lockstep agent: answers every scan of one robot with a fixed command.

It is the reference client of the sim node's lockstep protocol (see :mod:`fl_swarm_sim.sim_node`):
subscribe ``scan``, and for each scan publish ``cmd_vel_stamped`` with the scan's stamp. Used by
the benchmark and the protocol tests; ``delay_s`` makes it a slow thinker (it sleeps before
answering, so with ``delay_s`` > the sim's ``step_timeout_s`` its answers arrive late), and
``reset_every`` > 0 makes it end its episode via ``reset_episode`` every that many scans.

Parameters: ``robot_id`` (int), ``linear_x`` [m/s], ``angular_z`` [rad/s], ``delay_s`` [s],
``reset_every`` (int, 0 = never).
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from std_srvs.srv import Trigger

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.qos import COMMAND_QOS, SENSOR_QOS


class ResponderNode(Node):
    """Answers each scan of ``/robot_<robot_id>`` with ``(linear_x, angular_z)``."""

    def __init__(self, **kwargs: object) -> None:
        kwargs.setdefault("start_parameter_services", False)  # lean: fewer entities to wait on
        super().__init__("responder", **kwargs)

        def param(name: str, default: object, description: str) -> object:
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=description)
            ).value

        self.robot_id = int(param("robot_id", 0, "Which robot to answer for."))
        self.linear_x = float(param("linear_x", 0.1, "Forward speed command [m/s]."))
        self.angular_z = float(param("angular_z", 0.0, "Turn rate command [rad/s]."))
        self.delay_s = float(param("delay_s", 0.0, "Think time before each answer [s]."))
        self.reset_every = int(param("reset_every", 0, "Reset every N scans (0: never)."))
        self.scans = 0
        self._reset_client = self.create_client(
            Trigger, topics.robot_topic(self.robot_id, topics.RESET_EPISODE)
        )
        self._pub = self.create_publisher(
            TwistStamped, topics.robot_topic(self.robot_id, topics.CMD_VEL_STAMPED), COMMAND_QOS
        )
        self._sub = self.create_subscription(
            LaserScan, topics.robot_topic(self.robot_id, topics.SCAN), self._on_scan, SENSOR_QOS
        )
        self._msg = TwistStamped()
        self._msg.twist.linear.x = self.linear_x
        self._msg.twist.angular.z = self.angular_z

    def _on_scan(self, scan: LaserScan) -> None:
        self.scans += 1
        if self.delay_s > 0.0:
            time.sleep(self.delay_s)
        if self.reset_every and self.scans % self.reset_every == 0:
            self._reset_client.call_async(Trigger.Request())  # the reset is the answer
            return
        self._msg.header.stamp = scan.header.stamp
        self._pub.publish(self._msg)


def main(args: list[str] | None = None) -> int:
    return run_node(ResponderNode, name="responder", args=args, events_executor=True)


if __name__ == "__main__":
    sys.exit(main())

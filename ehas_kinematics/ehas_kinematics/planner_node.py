"""``motion_planner``: publishes the demand (y_d, y_d', y_d'', y_d''') of every actuator (3.12a).

* ``lockstep``: on each ``/clock`` tick t_k it publishes the demand at t_{k+1} (one tick ahead).
* ``realtime``: a 1 kHz loop on absolute wall-clock deadlines publishes the
  demand at the time elapsed since its start.

The single-cylinder rig's plan is the thesis sinusoid; the manipulator rigs add
task-space plans and inverse kinematics here.
"""
from __future__ import annotations

import time

from ehas_plant.runtime.node_common import (LOCKSTEP_QOS, REALTIME_QOS, TOPIC_DEMAND, TOPIC_MEASUREMENTS,
                                            TOPIC_TASK_DEMAND, RigNode, demand_channels, ns_of)
from ehas_plant.runtime.process import enter_loop, run_node, spin_by_mode
from ehas_plant.runtime.spin import TICK
from ehas_plant.runtime.stop import running
from ehas_plant.runtime.node_parameters import WAIT_REPORT_PERIOD, LiveDemand, Throttle
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .plans.motion import make_motion_plan

__all__ = ['PlannerNode', 'main']


class PlannerNode(RigNode):
    """Thin shell over the rig's motion plan (:func:`~ehas_kinematics.plans.motion.make_motion_plan`): the actuators'
    demands on ``/ehas/demand`` and, on a rig with a task space (the leg), its demand on ``/ehas/task/demand``.
    A plan the leg cannot follow (reach, knee branch, stroke) is refused at start, naming its first tick."""

    LIVE_PARAMETERS = LiveDemand    # rig.demand.amplitude / frequency (bench), until the demand starts

    def __init__(self, **kwargs) -> None:
        super().__init__('motion_planner', **kwargs)
        self.motion = make_motion_plan(self.rig)
        self.channels = demand_channels(self.names)
        self.pub = self.channel_publisher(TOPIC_DEMAND, self.channels)
        self.task_channels = list(self.motion.task_channels)
        self.pub_task = self.channel_publisher(TOPIC_TASK_DEMAND, self.task_channels) if self.task_channels else None
        self.live = False
        self.next_k: int | None = None   # lockstep: the next tick whose demand is still to publish
        if self.mode == 'lockstep':
            self.create_subscription(Clock, '/clock', self._on_clock, LOCKSTEP_QOS)
        else:
            # realtime: the demand's t = 0 is the rig's first measurement (the plant starts after the graph is up)
            self.first_sub = self.create_subscription(JointState, TOPIC_MEASUREMENTS, self._on_first_measurement,
                                                      REALTIME_QOS, raw=True)

    def publish(self, k: int, stamp_ns: int) -> None:
        """Publish the demands of t_k = k * tick (the simulator's t), stamped ``stamp_ns``."""
        dem, task = self.motion.sample(k * self.tick)
        self.pub.publish(dem, stamp_ns)
        if self.pub_task is not None:
            self.pub_task.publish(task, stamp_ns)

    def _on_clock(self, msg: Clock) -> None:
        """Tick t_k: publish the demand of t_{k+1} (and, on the first tick, of t_k too).

        The demand is open loop, so running one tick ahead takes the planner off the
        lockstep's critical path: the controller has demand k before measurement k.
        """
        k = ns_of(msg.clock) // self.tick_ns
        if self.next_k is None or k >= self.next_k:
            self.next_k = k
        while self.next_k <= k + 1 and not (self.ticks and self.next_k >= self.ticks):
            self.publish(self.next_k, self.next_k * self.tick_ns)
            self.next_k += 1

    def _on_first_measurement(self, _msg: bytes) -> None:
        self.live = True

    def loop(self):
        """Realtime: the timed loop (a generator run by spin.Host); lockstep: none (message-driven)."""
        return self.run_realtime() if self.mode == 'realtime' else None

    def run_realtime(self):
        # real-time scheduling from the start, not only once the demand runs: waiting on the normal scheduler
        # beside the rig's FIFO loops, the node's DDS threads were starved and its reader matched the
        # io_module's measurements seconds late (the demand, and so the first command, came late)
        enter_loop(self, 'realtime loop')
        report = Throttle(WAIT_REPORT_PERIOD)
        while running() and not self.live:
            yield 0.05
            if report():
                self.get_logger().info(f'waiting for the first measurement on {TOPIC_MEASUREMENTS} '
                                       f'(the demand starts with it; {self.count_publishers(TOPIC_MEASUREMENTS)} '
                                       f'publisher(s))')
        self.destroy_subscription(self.first_sub)   # one reader less for the io_module to serve each tick
        self.spinner.refresh()
        k = 0
        while running():
            self.publish(k, time.time_ns())
            k += 1
            if self.ticks and k >= self.ticks:
                break
            yield TICK


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, args, spin=spin_by_mode)


if __name__ == '__main__':
    raise SystemExit(main())

"""``motion_planner``: publishes the demand (y_d, y_d', y_d'', y_d''') of every actuator (3.12a).

* ``lockstep``: on each ``/clock`` tick t_k it publishes the demand at t_{k+1} (one tick ahead).
* ``realtime``: a 1 kHz loop on absolute wall-clock deadlines publishes the
  demand at the time elapsed since its start.

With the quadruped's foothold registration (``plan.foothold_registration``,
:mod:`ehas_kinematics.plans.footholds`) the planner also reads ``/ehas/measurements``: the demand of
tick k_td + 1 waits for the measurement of touchdown tick k_td (lockstep: exactly the simulator's order);
realtime registers the newest measurement at its own tick.

The single-cylinder rig's plan is the thesis sinusoid; the manipulator rigs add
task-space plans and inverse kinematics here.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from ehas_plant.runtime.channel_codec import shared_codec
from ehas_plant.runtime.message_guard import MessageGuard, Rejected
from ehas_plant.runtime.node_common import (LOCKSTEP_QOS, REALTIME_QOS, TOPIC_DEMAND, TOPIC_MEASUREMENTS,
                                            TOPIC_TASK_DEMAND, RigNode, demand_channels, diagnostic_array,
                                            measurement_channels, ns_of)
from ehas_plant.runtime.process import enter_loop, run_node, spin_by_mode
from ehas_plant.runtime.spin import TICK
from ehas_plant.runtime.stop import running, safe_publish
from ehas_plant.runtime.node_parameters import WAIT_REPORT_PERIOD, LiveDemand, Throttle
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .plans.motion import foothold_registration, make_motion_plan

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
        self.clock_k = -1                # lockstep: the newest /clock tick
        self.registration = foothold_registration(self.motion)
        self.latest: list[float] | None = None    # realtime: the newest measured strokes
        if self.registration is not None:
            self.guard = MessageGuard()
            self.codec_meas = shared_codec(measurement_channels(self.names), TOPIC_MEASUREMENTS)
            self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
            self.channel_subscription(TOPIC_MEASUREMENTS, self._on_measurement)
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
        self.clock_k = max(self.clock_k, k)
        self._publish_ready()

    def _publish_ready(self) -> None:
        """Lockstep: publish every demand up to one tick past the clock, stopping at one that waits for a
        touchdown's measurement (the foothold registration)."""
        if self.next_k is None:
            return
        k = self.clock_k
        reg = self.registration
        while self.next_k <= k + 1 and not (self.ticks and self.next_k >= self.ticks):
            if reg is not None and reg.needs(self.next_k) is not None:
                return                   # _on_measurement resumes
            self.publish(self.next_k, self.next_k * self.tick_ns)
            self.next_k += 1

    def _on_measurement(self, msg) -> None:
        """The measured strokes for the foothold registration (lockstep: tick k of the stamp)."""
        try:
            stamp, vals = self.guard.sample(self.codec_meas, msg, TOPIC_MEASUREMENTS)
        except Rejected as exc:
            safe_publish(self.pub_diag, diagnostic_array(self, 2, 'motion_planner', str(exc), self.rig.name))
            return
        if self.mode == 'realtime':
            self.latest = list(vals[:len(self.names)])
            return
        self.registration.observe(stamp // self.tick_ns, vals[:len(self.names)])
        self._publish_ready()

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
            if self.registration is not None and self.latest is not None:
                self.registration.observe_latest(k, self.latest)
            self.publish(k, time.time_ns())
            k += 1
            if self.ticks and k >= self.ticks:
                break
            yield TICK


def main(args: list[str] | None = None, started=None) -> int:
    """Entry point (``started``: the process's participant made first, :mod:`ehas_plant.runtime.launch`)."""
    return run_node(PlannerNode, args, spin=spin_by_mode, started=started)


if __name__ == '__main__':
    raise SystemExit(main())

"""``forward_kinematics``: the measured strokes to the measured task space, at the rate of the measurements.

In: ``/ehas/measurements`` (the io_module's SI strokes). Out: ``/ehas/task/measured`` (the leg: foot
``foot/x``, ``foot/z`` [m] in the leg frame, spec 2.2, thesis 4.8a-f; the quadruped: the body centre, the
centre of mass and each foot relative to its anchor, ``motion.QUADRUPED_TASK_MEASURED``), stamped with the sample it
comes from, one message per measurement (1 kHz). It is off the control path: nothing waits for it.
Core: :func:`ehas_kinematics.plans.motion.make_task_kinematics`.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from ehas_plant.errors import ConfigError, RigError
from ehas_plant.runtime.channel_codec import shared_codec
from ehas_plant.runtime.message_guard import MessageGuard, Rejected
from ehas_plant.runtime.node_common import (TOPIC_MEASUREMENTS, TOPIC_TASK_MEASURED, RigNode, SampleTicks,
                                            diagnostic_array, measurement_channels)
from ehas_plant.runtime.process import enter_loop, run_node
from ehas_plant.runtime.spin import spin_forever
from ehas_plant.runtime.stop import safe_publish
from sensor_msgs.msg import JointState

from .plans.motion import make_task_kinematics

__all__ = ['ForwardKinematicsNode', 'main']


class ForwardKinematicsNode(RigNode):
    """Thin shell over the rig's task kinematics."""

    def __init__(self, **kwargs) -> None:
        super().__init__('forward_kinematics', **kwargs)
        self.fk = make_task_kinematics(self.rig)
        if self.fk is None:
            raise ConfigError(f'rig {self.rig.name!r} (mechanism {self.rig.mechanism_type!r}) has no task space')
        self.codec_meas = shared_codec(measurement_channels(self.names), TOPIC_MEASUREMENTS)
        self.channels = list(self.fk.channels)
        self.n = len(self.names)
        self.guard = MessageGuard()
        self.sample_ticks = SampleTicks(self.mode, self.tick_ns)   # the plan's tick of a measurement
        self.pub = self.channel_publisher(TOPIC_TASK_MEASURED, self.channels)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.channel_subscription(TOPIC_MEASUREMENTS, self._on_measurement)

    def _on_measurement(self, msg: bytes | JointState) -> None:
        try:
            stamp, vals = self.guard.sample(self.codec_meas, msg, TOPIC_MEASUREMENTS)
            foot = self.fk.forward(list(vals[:self.n]), self.sample_ticks.of(stamp))   # tick k, as the simulator's
        except (Rejected, RigError) as exc:
            safe_publish(self.pub_diag, diagnostic_array(self, 2, 'forward_kinematics', str(exc), self.rig.name))
            return
        self.pub.publish(foot, stamp)


def _spin(node: ForwardKinematicsNode) -> None:
    """Message-driven; in a realtime run at the node's ``rt_priority`` (below the control path's), so that
    a loaded machine does not starve it and the measured task topic keeps one message per sample."""
    enter_loop(node, 'forward kinematics')     # lockstep: rt_priority 0, the normal scheduler
    spin_forever(node)


def main(args: list[str] | None = None, started=None) -> int:
    """Entry point (``started``: the process's participant made first, :mod:`ehas_plant.runtime.launch`)."""
    return run_node(ForwardKinematicsNode, args, spin=_spin, started=started)


if __name__ == '__main__':
    raise SystemExit(main())

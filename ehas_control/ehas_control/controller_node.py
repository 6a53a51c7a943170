"""``valve_controller``: one node per valve running PI / PID / CFFPI / OSFFPI / OSFFPID.

In: ``/ehas/measurements`` (its actuator's position) and ``/ehas/demand``
(y_d, y_d', y_d'', y_d''' of its actuator). Out: ``/ehas/<valve>/command``, a
named-channel JointState with the voltage and every component (V_f0, v_fl,
v_fbeta, v_b), the error and the feedforward's pressure estimates, stamped with
the sample it answers.

* ``lockstep``: answers tick k once both the measurement and the demand stamped
  t_k have arrived.
* ``realtime``: answers every measurement with the newest demand.

Parameters: ``actuator`` (which valve; default the rig's first), ``mode``, and
the rig's ``rig.*`` parameters (the controller type, gains and model set come
from ``rig.controller``). On a plan with phases (the quadruped) the law changes at the phase
boundaries (:mod:`ehas_control.laws.phased`), at the tick ``stamp // tick`` as in the offline simulator.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from ehas_plant.errors import ConfigError, RigError
from collections.abc import Sequence

from ehas_plant.runtime.channel_codec import ChannelCodec, shared_codec
from ehas_plant.runtime.node_common import (COMMAND_FIELDS, TOPIC_DEMAND, TOPIC_MEASUREMENTS, RigNode, SampleTicks,
                                            command_channels, command_topic, demand_channels,
                                            diagnostic_array, measurement_channels, param_or)
from ehas_plant.runtime.process import enter_loop, run_node
from ehas_plant.runtime.spin import spin_forever
from ehas_plant.runtime.stop import safe_publish
from ehas_plant.runtime.message_guard import MessageGuard, Rejected
from ehas_plant.runtime.node_parameters import GUARD_PARAMETERS, STAMP_FUTURE_TICKS, LiveGains, NodeParam
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from .laws.controllers import VoltageCommand
from .laws.phased import PhasedController, make_valve_controller
from .monitoring.gate import DEFAULT_STALE_TICKS, GatedMonitor
from .monitoring.monitor import ConditionMonitor, demand_phase

__all__ = ['ValveControllerNode', 'main']

if VoltageCommand._fields != COMMAND_FIELDS:  # the command topic's channel layout is VoltageCommand's
    raise ImportError(f'VoltageCommand fields {VoltageCommand._fields} != command channels {COMMAND_FIELDS}')


class ValveControllerNode(RigNode):
    """Thin shell over one :class:`ehas_control.laws.controllers.ValveController`.

    Every incoming message passes :class:`~ehas_plant.runtime.message_guard.MessageGuard` first (channels, length,
    finite values, a stamp inside the mode's window, no second message for a tick); a refused one is counted
    by kind on ``/diagnostics`` and changes nothing: the controller answers the good ones only."""

    NODE_PARAMETERS = (
        NodeParam('actuator', Parameter.Type.STRING, "the valve this controller drives (default: the rig's first)"),
        NodeParam('condition_monitor', True, "score each demand cycle (thesis 4.6) on /diagnostics (bench rigs)"),
        NodeParam('monitor_stale_ticks', DEFAULT_STALE_TICKS, 'realtime: identical measurements in a row that mean '
                  'the plant is not ticking; the monitor is not fed then (ehas_control.monitoring.gate)', unit='1',
                  minimum=1),
        STAMP_FUTURE_TICKS,
    ) + GUARD_PARAMETERS
    LIVE_PARAMETERS = LiveGains     # rig.controller.gains.* (and the valve's own override): from the next tick

    def __init__(self, **kwargs) -> None:
        super().__init__('valve_controller', **kwargs)
        names = self.names
        self.actuator = param_or(self, 'actuator', names[0])
        if self.actuator not in names:
            raise ConfigError(f"parameter 'actuator' = {self.actuator!r}; the rig's actuators are {names}")
        self.index = names.index(self.actuator)
        act = self.rig.actuators[self.index]
        # the plan's per-phase laws (the quadruped, spec 3.5, 4.5): switched by tick index as the simulator does
        from ehas_kinematics.plans.motion import controller_phases
        self.controller = make_valve_controller(self.rig, act, controller_phases(self.rig), self.rig.timing.tick)
        self.phased = isinstance(self.controller, PhasedController)
        # one update now, not on the first tick: the laws run interpreted (ehas_plant.physics.jit), but a law run
        # compiled (the consistent servo feedforward) loads from numba's cache here, ~0.4 s with numba's set-up;
        # reset() then restores the initial state exactly
        self.controller.update((0.0, 0.0, 0.0, 0.0), 0.0)
        self.controller.reset()
        self.ch_cmd = command_channels(self.actuator)
        self.pub = self.channel_publisher(command_topic(self.actuator), self.ch_cmd)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.codec_meas = shared_codec(measurement_channels(names), TOPIC_MEASUREMENTS)
        self.codec_dem = shared_codec(demand_channels(names), TOPIC_DEMAND)
        self.channel_subscription(TOPIC_MEASUREMENTS, self._on_measurement)
        self.channel_subscription(TOPIC_DEMAND, self._on_demand)
        self.meas: dict[int, float] = {}
        self.dem: dict[int, tuple[float, float, float, float]] = {}
        self.latest_demand: tuple[float, float, float, float] | None = None
        self.last_answered = 0       # lockstep: the newest tick answered
        self.answered_any = False
        self.last_stamp_ns = 0       # the newest sample's stamp
        self.guard = MessageGuard()
        self.sample_ticks = SampleTicks(self.mode, self.tick_ns)   # realtime: the plan's tick of a measurement
        self.latest_demand_ns = 0     # realtime: the newest demand's stamp
        self.demand_age = 0           # realtime: measurements answered since the newest demand
        self.demand_lost = False
        self.future_ticks = int(self.get_parameter('stamp_future_ticks').value)
        self.max_age = float(self.get_parameter('stamp_max_age').value)
        self.max_lead = float(self.get_parameter('stamp_max_lead').value)
        # condition monitoring (thesis 4.6): per-cycle feedback deviation from a baseline, /diagnostics
        # (bench rigs: its phases follow the bench's sinusoid; the leg's monitor is not built, issue 8)
        self.monitor = ConditionMonitor() if param_or(self, 'condition_monitor', True) and self.rig.plan is None \
            and len(self.names) == 1 \
            else None
        if self.monitor is not None and self.mode == 'realtime':   # score only ticks of a running plant
            self.monitor = GatedMonitor(self.monitor, int(param_or(self, 'monitor_stale_ticks', DEFAULT_STALE_TICKS)))
        self.get_logger().info(f'{self.rig.controller.type} on {self.actuator!r}, mode {self.mode}')

    def _checked(self, msg: bytes | JointState, codec: ChannelCodec, topic: str,
                 pending: dict) -> tuple[int, Sequence[float]] | None:
        """(stamp [ns], values) of an input that passes the checks, else None (counted, reported)."""
        try:
            stamp, values = self.guard.sample(codec, msg, topic)
            if self.mode == 'realtime':
                MessageGuard.wall_window(topic, stamp, time.time_ns(), self.max_age,
                                         self.max_lead)
            else:
                k = stamp // self.tick_ns
                MessageGuard.tick_window(topic, k, self.last_answered + (1 if self.answered_any else 0),
                                         self.last_answered, self.future_ticks)
                if k in pending:
                    raise Rejected('duplicate', f'{topic}: a second message for tick {k}')
        except Rejected as exc:
            if self.guard.reject(topic, exc):
                text, vals = self.guard.report()
                safe_publish(self.pub_diag, diagnostic_array(self, 1, f'valve_controller/{self.actuator}', text,
                                                             controller=self.rig.controller.type, **vals))
            return None
        return stamp, values

    def _on_measurement(self, msg: bytes | JointState) -> None:
        checked = self._checked(msg, self.codec_meas, TOPIC_MEASUREMENTS, self.meas)
        if checked is None:
            return
        stamp, values = checked
        y = values[self.index]
        if self.mode == 'realtime':
            k = self.sample_ticks.of(stamp)
            if isinstance(self.monitor, GatedMonitor):
                self.monitor.sample(values)
            if self.latest_demand is not None:
                self.demand_age += 1
                if self.demand_age > self.rig.io.watchdog_ticks:
                    # no new demand for watchdog_ticks samples: the planner is gone; command 0 V (the safe output)
                    if not self.demand_lost:
                        self.demand_lost = True
                        self.get_logger().error(f'{self.actuator}: no demand for {self.rig.io.watchdog_ticks} '
                                                f'ticks; commanding 0 V')
                        safe_publish(self.pub_diag, diagnostic_array(
                            self, 2, f'valve_controller/{self.actuator}',
                            f'{self.actuator}: no demand for {self.rig.io.watchdog_ticks} ticks; commanding 0 V',
                            watchdog='demand', ticks=self.demand_age - 1, last_input_ns=self.latest_demand_ns,
                            stamp_ns=stamp))
                    self.pub.publish([0.0] * len(self.ch_cmd), stamp)
                    return
                if self.demand_lost:
                    self.demand_lost = False
                    self._diag(0, f'{self.actuator}: demand again')
                self._answer(k, stamp, self.latest_demand, y)
            return
        k = stamp // self.tick_ns
        self.meas[k] = y
        self._try(k)

    def _on_demand(self, msg: bytes | JointState) -> None:
        checked = self._checked(msg, self.codec_dem, TOPIC_DEMAND, self.dem)
        if checked is None:
            return
        stamp, values = checked
        v = values[4 * self.index:4 * self.index + 4]
        d = (v[0], v[1], v[2], v[3])
        if self.mode == 'realtime':
            self.latest_demand = d
            self.latest_demand_ns = stamp
            self.demand_age = 0
            return
        k = stamp // self.tick_ns
        self.dem[k] = d
        self._try(k)

    def _try(self, k: int) -> None:
        if k in self.meas and k in self.dem:
            self._answer(k, k * self.tick_ns, self.dem.pop(k), self.meas.pop(k))

    def _answer(self, k: int, stamp_ns: int, demand: tuple[float, float, float, float], y: float) -> None:
        """Command for the measurement of tick ``k`` (the plan's, :class:`SampleTicks`), stamped ``stamp_ns``."""
        self.last_stamp_ns = stamp_ns
        self.last_answered = k
        self.answered_any = True
        try:
            if self.phased:
                self.controller.select(k)
            cmd = self.controller.update(demand, y)
        except RigError as exc:
            # a NaN input: command 0 V (the io_module forwards it) and say why
            self._diag(2, f'{self.actuator}: {exc}; commanding 0 V')
            self.pub.publish([0.0] * len(self.ch_cmd), stamp_ns)
            return
        self.pub.publish(cmd, stamp_ns)
        if self.monitor is not None:
            dem = self.rig.demand
            status = self.monitor.update(stamp_ns * 1e-9, demand_phase(demand, dem.amplitude, dem.frequency), cmd)
            if status is not None:
                self._condition(status)

    def _condition(self, st) -> None:
        """One status per completed cycle on ``valve_controller/<act>/condition`` (OK, WARN, ERROR)."""
        if st.transition and st.level == 2:   # one call site per severity (rclpy caches it by caller)
            self.get_logger().error(f'{self.actuator} condition ERROR: {st.message()}')
        elif st.transition and st.level == 1:
            self.get_logger().warning(f'{self.actuator} condition WARN: {st.message()}')
        safe_publish(self.pub_diag, diagnostic_array(
            self, st.level, f'valve_controller/{self.actuator}/condition', st.message(),
            controller=self.rig.controller.type, cycle=st.cycle, state=st.state, score=f'{st.score:.4f}',
            error_ratio=f'{st.error_ratio:.3f}', reversal_share=f'{st.reversal_share:.3f}',
            offset_share=f'{st.offset_share:.3f}', pressure_difference=f'{st.pressure_difference:.4g}',
            velocity_corr=f'{st.velocity_corr:.3f}',
            likely_cause=st.likely_cause))

    def safe_state(self, reason: str) -> None:
        """Fatal error: command 0 V for the newest sample taken; :func:`run_node` calls it before exiting."""
        stamp = max(self.meas, default=self.last_answered) * self.tick_ns if self.mode == 'lockstep' \
            else self.last_stamp_ns
        self.pub.publish([0.0] * len(self.ch_cmd), stamp)
        self.get_logger().error(f'{reason}: commanding 0 V')

    def _diag(self, level: int, message: str) -> None:
        safe_publish(self.pub_diag, diagnostic_array(self, level, f'valve_controller/{self.actuator}', message,
                                                     controller=self.rig.controller.type))


def _spin(node: ValveControllerNode) -> None:
    enter_loop(node, node.mode)
    spin_forever(node)


def main(args: list[str] | None = None, started=None) -> int:
    """Entry point (``started``: the process's participant made first, :mod:`ehas_plant.runtime.launch`)."""
    return run_node(ValveControllerNode, args, spin=_spin, started=started)


if __name__ == '__main__':
    raise SystemExit(main())

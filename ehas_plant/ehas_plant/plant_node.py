"""``plant``: the emulated rig's physics, LVDTs, pump pressure transducer and flowmeter.

Publishes the analog sensor voltages (``/ehas/sensors``) and, for analysis, the
true state (``/ehas/plant/state``); takes the
coil voltages (``/ehas/coil``) from the io_module.

Modes (parameter ``mode``):

* ``lockstep``: the plant is the clock. It publishes ``/clock`` = t_k and the
  sensors sampled at t_k, waits for the coil voltages stamped t_k, holds them over
  [t_k, t_k+1), advances, and repeats. Before t_0 it waits until every node of the
  graph has matched its topics (``wait_subscribers``), so nothing is lost.
* ``realtime``: a 1 kHz loop on absolute wall-clock deadlines advances one tick
  with the newest coil voltage and publishes the sensors; no ``/clock``.

Stops by itself after ``ticks`` ticks (0: run until interrupted).
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .runtime.channel_codec import ChannelCodec

from rclpy.parameter import Parameter

from .errors import ConfigError, RigError
from .runtime.message_guard import MessageGuard, Rejected
from .runtime.node_parameters import GUARD_PARAMETERS, WAIT_REPORT_PERIOD, NodeParam, Throttle
from .runtime.node_common import (LOCKSTEP_QOS, TOPIC_COIL, TOPIC_PLANT_STATE, TOPIC_READY,
                                  TOPIC_SENSORS, RigNode,
                                  coil_channels, diagnostic_array, param_or,
                                  plant_state_channels, sensor_channels,
                                  stamp_of)
from .runtime.process import LAST_SAMPLES_WAIT, acknowledge_last_samples, enter_loop, run_node
from .runtime.spin import TICK, run_hosted
from .runtime.stop import running, safe_publish
from .physics.plant import make_plant
from .io.sensors import RigSensors

__all__ = ['PlantNode', 'main']


class PlantNode(RigNode):
    """Thin shell over the rig's plant (:func:`~ehas_plant.physics.plant.make_plant`: actuators + mechanism +
    supply) and its sensors (:class:`~ehas_plant.io.sensors.RigSensors`)."""

    NODE_PARAMETERS = (
        NodeParam('wait_topics', Parameter.Type.STRING_ARRAY, "readers each topic needs before the clock starts, "
                  "'topic=count' (the bringup lists every rig topic)"),
        NodeParam('wait_ready', Parameter.Type.STRING_ARRAY, "nodes whose loop must run before the clock starts "
                  "(each publishes /ehas/ready from then on; the bringup lists every node of the rig)"),
        NodeParam('graph_timeout', 60.0, 'how long to wait for the graph before giving up', unit='s', minimum=0.0),
        NodeParam('settle_time', 0.5, 'wait after the graph is up, before tick 0', unit='s', minimum=0.0),
        NodeParam('stall_timeout', 30.0, 'lockstep: end the run when no coil voltage came for this long', unit='s',
                  minimum=0.0),
    ) + GUARD_PARAMETERS

    def __init__(self, **kwargs) -> None:
        super().__init__('plant', **kwargs)
        self.plant = make_plant(self.rig)
        self.sensors = RigSensors(self.rig.actuators)
        self.mechanism_channels = tuple(self.plant.outputs().mechanism)
        self.ch_sensors = sensor_channels(self.names)
        self.ch_coil = coil_channels(self.names)
        self.ch_state = plant_state_channels(self.names, self.mechanism_channels)
        self.pub_sensors = self.channel_publisher(TOPIC_SENSORS, self.ch_sensors)
        self.pub_state = self.channel_publisher(TOPIC_PLANT_STATE, self.ch_state)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_clock = self.create_publisher(Clock, '/clock', LOCKSTEP_QOS) if self.mode == 'lockstep' else None
        self.codec_coil = ChannelCodec(self.ch_coil, TOPIC_COIL)
        self.sub_coil = self.channel_subscription(TOPIC_COIL, self._on_coil)
        self.k = 0
        self.coil = [0.0] * len(self.names)
        self.pending: dict[int, list[float]] = {}
        self.done = False
        self.overruns = 0
        self.guard = MessageGuard()
        self.coil_age = 0                  # realtime: ticks since the last coil message
        self.last_coil_ns = 0
        self.output_tripped = False        # realtime: the valve amplifiers dropped to 0 V (no I/O module)
        self.max_age = float(self.get_parameter('stamp_max_age').value)
        self.max_lead = float(self.get_parameter('stamp_max_lead').value)

    def _param(self, name: str, default):
        return param_or(self, name, default)

    # --- messages -------------------------------------------------------------------------
    def _on_coil(self, msg: bytes | JointState) -> None:
        """A coil message that passes :class:`~ehas_plant.runtime.message_guard.MessageGuard` (channels, length, finite,
        lockstep: the tick being waited for and no second one; realtime: a fresh stamp) is taken; a refused
        one is counted on ``/diagnostics`` and the plant holds the last valid coil voltage."""
        try:
            stamp, values = self.guard.sample(self.codec_coil, msg, TOPIC_COIL)
            if self.mode == 'realtime':
                MessageGuard.wall_window(TOPIC_COIL, stamp, time.time_ns(), self.max_age, self.max_lead)
            else:
                k = stamp // self.tick_ns
                MessageGuard.tick_window(TOPIC_COIL, k, self.k, self.k, 0)
                if k in self.pending:
                    raise Rejected('duplicate', f'{TOPIC_COIL}: a second coil message for tick {k}')
        except Rejected as exc:
            if self.guard.reject(TOPIC_COIL, exc):
                text, vals = self.guard.report()
                self.diagnostics(1, text, **vals)
            return
        values = list(values[:len(self.names)])   # then the io_module's latency channels
        if self.mode == 'realtime':
            self.coil = values
            self.coil_age = 0
            self.last_coil_ns = stamp
            if self.output_tripped:
                self.output_tripped = False
                self.diagnostics(0, 'output watchdog: coil voltages from the I/O module again', tick=self.k)
            return
        self.pending[stamp // self.tick_ns] = values

    def _publish_tick(self, t_ns: int | None = None) -> None:
        """Sample the sensors at t_k and publish them with the true state (and /clock in lockstep).

        Stamps: lockstep t_k = k * tick; realtime the wall-clock time of the sample.
        """
        if t_ns is None:
            t_ns = self.k * self.tick_ns
        out = self.plant.outputs()
        v = self.sensors.sample(out.position, out.pump_pressure, out.pump_flow)
        # the sensors first: they start the tick's critical path (io_module -> controller -> io_module)
        self.pub_sensors.publish(v, t_ns)
        if self.pub_clock is not None:
            safe_publish(self.pub_clock, Clock(clock=stamp_of(t_ns)))
        state = []
        for i in range(len(self.names)):
            state += [out.position[i], out.velocity[i], out.cap_pressure[i], out.rod_pressure[i], out.spool[i]]
        state += [out.pump_pressure, out.pump_flow, float(sum(out.valve_flow))]
        state += [out.mechanism[c] for c in self.mechanism_channels]
        self.pub_state.publish(state, t_ns)

    def diagnostics(self, level: int, message: str, **values: object) -> None:
        safe_publish(self.pub_diag, diagnostic_array(self, level, 'plant', message, self.rig.name, **values))

    # --- loops (generators run by spin.Host: alone, or with other nodes in a container) -----------------
    def loop(self):
        return self.run_lockstep() if self.mode == 'lockstep' else self.run_realtime()

    def run_lockstep(self):
        """Wait for the graph, then tick: publish t_k, wait for coil t_k, advance."""
        yield from self._wait_for_graph()
        enter_loop(self, 'lockstep loop')
        self._publish_tick()
        started = time.monotonic()
        stall = float(self._param('stall_timeout', 30.0))
        last_progress = time.monotonic()
        while running() and not self.done:
            yield 0.5
            if self.k in self.pending:
                last_progress = time.monotonic()
            elif time.monotonic() - last_progress > stall:
                raise RigError(f'lockstep stalled: no coil voltage for tick {self.k} within {stall:g} s '
                               f'(a node stopped answering or a message was lost)')
            while self.k in self.pending:
                coil = self.pending.pop(self.k)
                self.plant.advance(coil, self.tick)
                self.k += 1
                if self.ticks and self.k >= self.ticks:
                    self.done = True
                    self._run_complete(time.monotonic() - started)
                    break
                self._publish_tick()

    def _wait_for_graph(self):
        """Block until every topic in ``wait_topics`` ('topic=N') has N subscribers and every node in
        ``wait_ready`` publishes /ehas/ready (it creates that publisher when its loop runs), then settle.

        The bringup lists each rig topic with the number of readers the graph will
        have (controllers, io_module, recorder, ...), so the clock starts only when
        every message of tick 0 has somewhere to go, and every node, so that it starts
        only when each is there to answer it.
        """
        need: dict[str, int] = {}
        for item in self._param('wait_topics', []) or []:
            topic, _, n = str(item).partition('=')
            try:
                need[topic] = int(n)
            except ValueError:
                raise ConfigError(f"parameter 'wait_topics': {item!r} is not 'topic=count'") from None
        ready = [str(n) for n in self._param('wait_ready', []) or []]
        start = time.monotonic()
        timeout = float(self._param('graph_timeout', 60.0))
        report = Throttle(WAIT_REPORT_PERIOD)
        while running():
            yield 0.05
            missing = {t: (self.count_subscribers(t), n) for t, n in need.items() if self.count_subscribers(t) < n}
            unready = sorted(set(ready) - {i.node_name for i in self.get_publishers_info_by_topic(TOPIC_READY)})
            if not missing and not unready and self.sub_coil.get_publisher_count() >= 1:
                break
            if report():   # a plant started alone says what it waits for
                self.get_logger().info(
                    f'waiting for the graph ({time.monotonic() - start:.0f} of {timeout:g} s): '
                    + (f'topics short of readers (have, need) {missing}' if missing else 'every topic has its readers')
                    + (f'; loops not yet running {unready}' if unready else '')
                    + ('' if self.sub_coil.get_publisher_count() >= 1 else f'; no publisher of {TOPIC_COIL} yet'))
            if time.monotonic() - start > timeout:
                raise RigError(f'graph not up after {timeout:g} s: subscribers (have, need) {missing}'
                               + (f'; no publisher of {TOPIC_READY} (a running loop) in {unready}' if unready else ''))
        settle = time.monotonic() + float(self._param('settle_time', 0.5))
        while running() and time.monotonic() < settle:
            yield 0.05
        self.get_logger().info(f'graph up after {time.monotonic() - start:.2f} s; starting the clock')

    def run_realtime(self):
        """1 kHz on absolute deadlines: advance one tick with the newest coil voltage, publish."""
        enter_loop(self, 'realtime loop')     # before the wait: discovery and matching at the loop's priority
        yield from self._wait_for_graph()
        period = self.tick
        started = time.monotonic()
        limit = self.rig.io.output_watchdog_ticks
        while running() and not self.done:
            self.coil_age += 1
            if self.coil_age > limit and not self.output_tripped:
                # the valve amplifiers lose their signal: every valve to 0 V (the emulated hardware's own
                # output watchdog; the I/O module's watchdog_ticks acts first while it lives)
                self.output_tripped = True
                self.coil = [0.0] * len(self.names)
                self.get_logger().error(f'output watchdog: no coil voltage from the I/O module for {limit} ticks; '
                                        f'every valve at 0 V')
                self.diagnostics(2, f'output watchdog: no coil voltage from the I/O module for {limit} ticks; '
                                    f'every valve at 0 V', watchdog='output', tick=self.k, ticks=self.coil_age - 1,
                                 last_input_ns=self.last_coil_ns, stamp_ns=time.time_ns())
            self.plant.advance(self.coil, period)
            self.k += 1
            self._publish_tick(time.time_ns())
            if self.ticks and self.k >= self.ticks:
                self.done = True
                self._run_complete(time.monotonic() - started)
                break
            if not (yield TICK):
                self.overruns += 1
            if self.k % 1000 == 0:
                self.diagnostics(1 if self.overruns else 0, f'{self.overruns} overruns in {self.k} ticks',
                                 ticks=self.k, overruns=self.overruns)


    def _run_complete(self, wall: float) -> None:
        """The run's one real-time factor: its ticks over the wall time from the first tick to the last
        (start-up and shutdown excluded), in the log and, full precision, on ``/diagnostics`` (status
        ``plant``, message ``run complete``), from which ``analyze``, the run summary, ``--json`` and the
        bench take it (:func:`ehas_bringup.recording.mcap_reader.run_complete`)."""
        factor = self.k * self.tick / wall if wall > 0 else float('nan')
        late = f', {self.overruns} overruns' if self.mode == 'realtime' else ''
        self.get_logger().info(f'run complete: {self.k} ticks in {wall:.3f} s wall ({self.k / wall:.1f} ticks/s, '
                               f'{factor:.3f}x real time{late})')
        self.diagnostics(0, 'run complete', ticks=self.k, wall_time_s=repr(wall), realtime_factor=repr(factor),
                         ticks_per_s=f'{self.k / wall:.1f}', overruns=self.overruns, mode=self.mode)

    def finish(self) -> None:
        """After the loop: let the readers (the recorder above all) acknowledge the last samples of every
        publisher (:func:`~ehas_plant.runtime.process.acknowledge_last_samples`, the wait every node's process
        ends with) and say so in the log: ``last samples acknowledged`` tells the bringup the run is over
        (:data:`ehas_bringup.bringup.RUN_ENDED_MARK`), before this process's own teardown."""
        t0 = time.monotonic()
        if acknowledge_last_samples([self]):
            self.get_logger().info(f'last samples acknowledged after {time.monotonic() - t0:.3f} s')
        else:
            self.get_logger().warning(f'last samples not all acknowledged within {LAST_SAMPLES_WAIT:g} s')


def _spin(node: PlantNode) -> None:
    run_hosted(node)
    node.finish()


def main(args: list[str] | None = None, started=None) -> int:
    """Entry point (``started``: the process's participant made first, :mod:`ehas_plant.runtime.launch`)."""
    return run_node(PlantNode, args, spin=_spin, started=started)


if __name__ == '__main__':
    raise SystemExit(main())

"""``io_module``: the cRIO-like I/O module (NI 9215 A/D, NI 9263 D/A, +-10 V, 16 bit).

In: ``/ehas/sensors`` (analog voltages) -> A/D, scaling -> ``/ehas/measurements`` (SI).
Out: ``/ehas/<valve>/command`` -> clamp, D/A -> ``/ehas/coil``; with a watchdog that
puts the coil at 0 V and raises a ``/diagnostics`` error when no command arrives
within ``io.watchdog_ticks`` ticks (realtime mode).

* ``lockstep``: measurements follow each sensor sample; the coil message for t_k
  goes out once every valve has answered t_k.
* ``realtime``: a 1 kHz loop on absolute wall-clock deadlines (the cRIO loop)
  converts the newest sample and forwards the newest commands; it measures the
  sample-to-command latency and the missed deadlines and reports them.
"""
from __future__ import annotations

import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from .errors import RigError
from .runtime.node_parameters import GUARD_PARAMETERS
from .io.crio import RigIO
from .io.latency import LatencyWindow
from .runtime.message_guard import MessageGuard, Rejected
from .runtime.channel_codec import ChannelCodec
from .runtime.node_common import (COMMAND_FIELDS, TOPIC_COIL, TOPIC_MEASUREMENTS, TOPIC_SENSORS, RigNode,
                                  coil_channels, command_channels, command_topic, diagnostic_array,
                                  measurement_channels, received_ns, sensor_channels)
from .runtime.process import enter_loop, run_node, spin_by_mode
from .runtime.spin import FLUSH, TICK
from .runtime.stop import running, safe_publish

__all__ = ['IONode', 'main']

_VOLTAGE = COMMAND_FIELDS.index('voltage')
#: realtime: how many of its newest sample stamps the I/O module accepts commands for (0.256 s at 1 kHz)
_SAMPLE_MEMORY = 256


#: the plant's normal end on /diagnostics (status 'plant', message 'run complete'; PlantNode._run_complete)
_RUN_COMPLETE = b'run complete'

#: how many of the newest command latencies the timing diagnostics summarise (p50, p99, max)
LATENCY_WINDOW = 5000


class IONode(RigNode):
    """Thin shell over :class:`IOModule`, one per actuator.

    Every incoming message passes :class:`~ehas_plant.runtime.message_guard.MessageGuard` first: a bad sample is
    not measured (the last good one stays), a bad command is not forwarded (the valve keeps its last good
    command until the watchdog puts it at 0 V); each refusal is counted by kind on ``/diagnostics``.
    A command must answer a sample this node published (lockstep: a taken tick; realtime: one of the
    last ``_SAMPLE_MEMORY`` sample stamps), so made-up commands cannot drive a valve.
    """

    NODE_PARAMETERS = GUARD_PARAMETERS

    def __init__(self, **kwargs) -> None:
        super().__init__('io_module', **kwargs)
        self.rig_io = RigIO(self.rig.io, self.rig.actuators)   # the simulator's object: the same arithmetic
        self.io = self.rig_io.modules
        self.ch_sensors = sensor_channels(self.names)
        self.ch_meas = measurement_channels(self.names)
        self.ch_coil = coil_channels(self.names)
        self.pub_meas = self.channel_publisher(TOPIC_MEASUREMENTS, self.ch_meas)
        self.pub_coil = self.channel_publisher(TOPIC_COIL, self.ch_coil)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.codec_sensors = ChannelCodec(self.ch_sensors, TOPIC_SENSORS)
        self.channel_subscription(TOPIC_SENSORS, self._on_sensors)
        self.codec_cmd = {n: ChannelCodec(command_channels(n), command_topic(n)) for n in self.names}
        for i, n in enumerate(self.names):
            self.channel_subscription(command_topic(n), lambda m, info, i=i, n=n: self._on_command(i, n, m, info))
        self.commands: dict[int, dict[int, float]] = {}     # lockstep: tick -> valve index -> voltage
        self.latest_sensors: list[float] | None = None      # realtime: newest checked sample (volts)
        self.latest_cmd: list[tuple[float, int] | None] = [None] * len(self.names)
        self.last_sample_ns = 0
        # the newest sample-to-command latencies the 1 Hz timing diagnostics summarise (bounded: a list of every
        # command's latency grew by ~36 bytes a tick, ~65 MB in a 30-minute realtime run)
        self.latencies = LatencyWindow(LATENCY_WINDOW)
        self.latency = [0.0] * len(self.names)
        self.missed_deadlines = 0
        self.loops = 0
        self.saturations = 0
        self.last_diag = time.monotonic()
        self.guard = MessageGuard()
        self.max_age = float(self.get_parameter('stamp_max_age').value)
        self.max_lead = float(self.get_parameter('stamp_max_lead').value)
        self.last_sample_k = -1                              # lockstep: the newest sample tick measured
        self.done_k = -1                                     # lockstep: the newest tick whose coil went out
        self.sample_stamps: deque[int] = deque(maxlen=_SAMPLE_MEMORY)   # realtime: published sample stamps
        self.known_stamps: set[int] = set()
        self.last_cmd_stamp = [0] * len(self.names)          # realtime: the newest command taken per valve
        self.sample_age = 0                                  # realtime: loops since the newest sensor sample
        self.latest_sensors_ns = 0
        self.sensors_lost = False
        # realtime: the plant's 'run complete' status (/diagnostics) tells its normal end from a lost plant, so the
        # silence after its last tick ends this loop instead of tripping the sensor watchdog (a false ERROR)
        self.plant_complete = False
        if self.mode == 'realtime':
            self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10, raw=True)

    # --- conversion -----------------------------------------------------------------------
    def _rejected(self, topic: str, exc: Rejected) -> None:
        if self.guard.reject(topic, exc):
            text, values = self.guard.report()
            self.diagnostics(1, text, **values)

    def _measure(self, vals: list[float]) -> list[float] | None:
        """Sensor voltages (already checked) -> SI measurements; None (and an error status) if they fail."""
        try:
            return self.rig_io.measure(vals)
        except RigError as exc:
            self.diagnostics(2, f'bad sensor sample: {exc}')
            return None

    def _on_sensors(self, msg: bytes | JointState) -> None:
        try:
            stamp, vals = self.guard.sample(self.codec_sensors, msg, TOPIC_SENSORS)
            if self.mode == 'realtime':
                MessageGuard.wall_window(TOPIC_SENSORS, stamp, time.time_ns(), self.max_age, self.max_lead)
            else:
                MessageGuard.tick_window(TOPIC_SENSORS, stamp // self.tick_ns, self.last_sample_k + 1,
                                         self.last_sample_k + 1, 0)
        except Rejected as exc:
            self._rejected(TOPIC_SENSORS, exc)
            return
        if self.mode == 'realtime':
            self.latest_sensors = vals
            self.latest_sensors_ns = stamp
            self.sample_age = 0
            return
        meas = self._measure(vals)
        if meas is not None:
            self.last_sample_ns = stamp
            self.last_sample_k = stamp // self.tick_ns
            self.pub_meas.publish(meas, self.last_sample_ns)

    def _on_diagnostics(self, raw: bytes) -> None:
        """Realtime: note the plant's ``run complete`` status; the other statuses are skipped unparsed."""
        if self.plant_complete or _RUN_COMPLETE not in raw:
            return
        msg = deserialize_message(raw, DiagnosticArray)
        self.plant_complete = any(st.name == 'plant' and st.message == 'run complete' for st in msg.status)

    def _published_sample(self, stamp_ns: int) -> None:
        """Realtime: remember a published sample's stamp (the commands must answer one of them)."""
        if len(self.sample_stamps) == self.sample_stamps.maxlen:
            self.known_stamps.discard(self.sample_stamps[0])
        self.sample_stamps.append(stamp_ns)
        self.known_stamps.add(stamp_ns)

    def _command_value(self, i: int, name: str, msg: bytes | JointState) -> tuple[float, int] | None:
        """(voltage, stamp [ns]) of a command that passes the checks, else None (counted)."""
        topic = command_topic(name)
        try:
            stamp, vals = self.guard.sample(self.codec_cmd[name], msg, topic)
            v = vals[_VOLTAGE]
            if self.mode == 'realtime':
                if stamp not in self.known_stamps:
                    raise Rejected('unknown_sample', f'{topic}: stamp {stamp} answers no sample of the last '
                                                     f'{_SAMPLE_MEMORY} this I/O module published')
                if stamp < self.last_cmd_stamp[i]:
                    raise Rejected('stamp_past', f'{topic}: answers an older sample than the command taken')
            else:
                k = stamp // self.tick_ns
                MessageGuard.tick_window(topic, k, self.done_k + 1, self.last_sample_k, 0)
                if i in self.commands.get(k, {}):
                    raise Rejected('duplicate', f'{topic}: a second command for tick {k}')
        except Rejected as exc:
            self._rejected(topic, exc)
            return None
        return v, stamp

    def _on_command(self, i: int, name: str, msg: bytes | JointState, info: object = None) -> None:
        checked = self._command_value(i, name, msg)
        if checked is None:
            return
        v, stamp = checked
        if self.mode == 'realtime':
            # sample-to-command latency: DDS reception time of the command minus the sample it answers
            received = received_ns(info) or time.time_ns()
            self.latest_cmd[i] = (v, stamp)
            self.last_cmd_stamp[i] = stamp
            self.latency[i] = lat = (received - stamp) * 1e-9
            self.latencies.add(lat)
            return
        k = stamp // self.tick_ns
        slot = self.commands.setdefault(k, {})
        slot[i] = v
        if len(slot) == len(self.names):
            del self.commands[k]
            self.done_k = max(self.done_k, k)
            coil = []
            for j, io in enumerate(self.io):
                coil.append(io.output(slot[j]))
                self.saturations += int(io.saturated)
            self.pub_coil.publish(coil + [0.0] * len(coil), k * self.tick_ns)

    def safe_state(self, reason: str) -> None:
        """Fatal error: every coil to 0 V (the cRIO's safe output), stamped with the newest sample (lockstep)
        or now (realtime); :func:`run_node` calls it before the process exits non-zero."""
        stamp = time.time_ns() if self.mode == 'realtime' else self.last_sample_ns
        self.pub_coil.publish([0.0] * len(self.ch_coil), stamp)
        self.get_logger().error(f'{reason}: every coil commanded 0 V')

    def diagnostics(self, level: int, message: str, **values: object) -> None:
        safe_publish(self.pub_diag, diagnostic_array(self, level, 'io_module', message, self.rig.name, **values))

    # --- realtime loop (the cRIO loop) ----------------------------------------------------
    def loop(self):
        """Realtime: the cRIO loop (a generator run by spin.Host); lockstep: none (message-driven)."""
        return self.run_realtime() if self.mode == 'realtime' else None

    def run_realtime(self):
        enter_loop(self, 'cRIO loop')
        while running():
            now_ns = time.time_ns()
            self.sample_age += 1
            if self.latest_sensors is not None and self.sample_age > self.rig.io.watchdog_ticks:
                # no sample for watchdog_ticks loops: the plant (the LVDTs) is gone; nothing to measure,
                # nothing to answer: every coil to 0 V
                if not self.sensors_lost and self.plant_complete:
                    # the plant ran its ticks and stopped: the run's end, not a lost plant (the bringup stops
                    # this loop next)
                    self.sensors_lost = True
                    self.get_logger().info('the plant completed its run; every coil at 0 V until the end')
                elif not self.sensors_lost:
                    self.sensors_lost = True
                    self.get_logger().error(f'no sensor sample for {self.rig.io.watchdog_ticks} ticks; every coil '
                                            f'at 0 V')
                    self.diagnostics(2, f'no sensor sample for {self.rig.io.watchdog_ticks} ticks; every coil at 0 V',
                                     watchdog='sensor', ticks=self.sample_age - 1, last_input_ns=self.latest_sensors_ns,
                                     stamp_ns=now_ns)
                self.pub_coil.publish([0.0] * len(self.ch_coil), now_ns)
                self.loops += 1
                if self.ticks and self.loops >= self.ticks:
                    break
                if not (yield TICK):
                    self.missed_deadlines += 1
                continue
            if self.sensors_lost:
                self.sensors_lost = False
                self.diagnostics(0, 'sensor samples again')
            if self.latest_sensors is not None:
                vals = self._measure(self.latest_sensors)
                if vals is not None:
                    self._published_sample(now_ns)
                    self.pub_meas.publish(vals, now_ns)
                    # controllers in this process answer now, so their commands go out in this tick
                    # (alone in its process: nothing to wait for, the newest commands go out as before)
                    yield FLUSH
            coil = []
            for i, io in enumerate(self.io):
                cmd = self.latest_cmd[i]
                if cmd is not None:
                    self.latest_cmd[i] = None
                    coil.append(io.output(cmd[0]))
                    self.saturations += int(io.saturated)
                else:
                    held = io.missed_command()
                    if io.watchdog_tripped and io.ticks_since_command == self.rig.io.watchdog_ticks:
                        self.diagnostics(2, f'{self.names[i]}: watchdog: no command for '
                                            f'{self.rig.io.watchdog_ticks} ticks; coil at 0 V',
                                         watchdog='command', valve=self.names[i], ticks=io.ticks_since_command,
                                         last_input_ns=self.last_cmd_stamp[i], stamp_ns=now_ns)
                    coil.append(held)
            if all(c is not None for c in coil):
                self.pub_coil.publish(coil + self.latency, now_ns)
                self.latency = [0.0] * len(self.names)
            self.loops += 1
            if time.monotonic() - self.last_diag > 1.0:
                self._timing_diagnostics()
            if self.ticks and self.loops >= self.ticks:
                break
            if not (yield TICK):
                self.missed_deadlines += 1

    def _timing_diagnostics(self) -> None:
        self.last_diag = time.monotonic()
        vals = {'loops': self.loops, 'missed_deadlines': self.missed_deadlines, 'saturations': self.saturations}
        summary = self.latencies.summary()
        if summary is not None:
            p50, p99, top = (1e3 * v for v in summary)
            vals.update(latency_p50_ms=f'{p50:.3f}', latency_p99_ms=f'{p99:.3f}', latency_max_ms=f'{top:.3f}')
        tripped = any(io.watchdog_tripped for io in self.io)
        self.diagnostics(2 if tripped else 0, 'watchdog tripped' if tripped else 'ok', **vals)


def main(args: list[str] | None = None, started=None) -> int:
    """Entry point (``started``: the process's participant made first, :mod:`ehas_plant.runtime.launch`)."""
    return run_node(IONode, args, spin=spin_by_mode, started=started)


if __name__ == '__main__':
    raise SystemExit(main())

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

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from .errors import RigError
from .io_module import RigIO
from .node_common import (COMMAND_FIELDS, FLUSH, TICK, TOPIC_COIL, TOPIC_MEASUREMENTS, TOPIC_SENSORS, RigNode, channel_values, channels_msg, coil_channels, command_channels, command_topic,
                          diagnostic_array, enter_loop, measurement_channels, ns_of, run_node, running, safe_publish,
                          sensor_channels, spin_by_mode)

__all__ = ['IONode', 'main']

_VOLTAGE = COMMAND_FIELDS.index('voltage')


def _received_ns(info: object) -> int:
    """The reader's reception timestamp [ns] from rclpy's message info (dict or object), 0 if absent."""
    if isinstance(info, dict):
        return int(info.get('received_timestamp', 0) or 0)
    return int(getattr(info, 'received_timestamp', 0) or 0)


class IONode(RigNode):
    """Thin shell over :class:`IOModule`, one per actuator."""

    def __init__(self, **kwargs) -> None:
        super().__init__('io_module', **kwargs)
        self.rig_io = RigIO(self.rig.io, self.rig.actuators)   # the simulator's object: the same arithmetic
        self.io = self.rig_io.modules
        self.pub_meas = self.create_publisher(JointState, TOPIC_MEASUREMENTS, self.qos)
        self.pub_coil = self.create_publisher(JointState, TOPIC_COIL, self.qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, TOPIC_SENSORS, self._on_sensors, self.qos)
        self.ch_sensors = sensor_channels(self.names)
        self.ch_meas = measurement_channels(self.names)
        self.ch_coil = coil_channels(self.names)
        self.ch_cmd = {n: command_channels(n) for n in self.names}
        for i, n in enumerate(self.names):
            self.create_subscription(JointState, command_topic(n),
                                     lambda m, info, i=i, n=n: self._on_command(i, n, m, info), self.qos)
        self.commands: dict[int, dict[int, float]] = {}     # lockstep: tick -> valve index -> voltage
        self.latest_sensors: JointState | None = None       # realtime: newest sample
        self.latest_cmd: list[tuple[float, int] | None] = [None] * len(self.names)
        self.last_sample_ns = 0
        self.latencies: list[int] = []
        self.latency = [0.0] * len(self.names)
        self.missed_deadlines = 0
        self.loops = 0
        self.saturations = 0
        self.last_diag = time.monotonic()

    # --- conversion -----------------------------------------------------------------------
    def _measure(self, msg: JointState) -> list[float] | None:
        try:
            return self.rig_io.measure(channel_values(msg, self.ch_sensors, TOPIC_SENSORS))
        except RigError as exc:
            self.diagnostics(2, f'bad sensor sample: {exc}')
            return None

    def _on_sensors(self, msg: JointState) -> None:
        if self.mode == 'realtime':
            self.latest_sensors = msg
            return
        self.last_sample_ns = ns_of(msg.header.stamp)
        vals = self._measure(msg)
        if vals is not None:
            safe_publish(self.pub_meas, channels_msg(self.ch_meas, vals, self.last_sample_ns))

    def _on_command(self, i: int, name: str, msg: JointState, info: object = None) -> None:
        try:
            v = channel_values(msg, self.ch_cmd[name], command_topic(name))[_VOLTAGE]
        except RigError as exc:
            self.diagnostics(2, f'bad command: {exc}')
            v = math.nan
        stamp = ns_of(msg.header.stamp)
        if self.mode == 'realtime':
            # sample-to-command latency: DDS reception time of the command minus the sample it answers
            received = _received_ns(info) or time.time_ns()
            self.latest_cmd[i] = (v, stamp)
            self.latency[i] = (received - stamp) * 1e-9
            self.latencies.append(received - stamp)
            return
        k = stamp // self.tick_ns
        slot = self.commands.setdefault(k, {})
        slot[i] = v
        if len(slot) == len(self.names):
            del self.commands[k]
            coil = []
            for j, io in enumerate(self.io):
                if not math.isfinite(slot[j]):
                    self.diagnostics(2, f'{self.names[j]}: non-finite command {slot[j]!r}; coil held at 0 V')
                coil.append(io.output(slot[j]))
                self.saturations += int(io.saturated)
            safe_publish(self.pub_coil, channels_msg(self.ch_coil, coil + [0.0] * len(coil), k * self.tick_ns))

    def safe_state(self, reason: str) -> None:
        """Fatal error: every coil to 0 V (the cRIO's safe output), stamped with the newest sample (lockstep)
        or now (realtime); :func:`run_node` calls it before the process exits non-zero."""
        stamp = time.time_ns() if self.mode == 'realtime' else self.last_sample_ns
        safe_publish(self.pub_coil, channels_msg(self.ch_coil, [0.0] * len(self.ch_coil), stamp))
        self.get_logger().error(f'{reason}: every coil commanded 0 V')

    def diagnostics(self, level: int, message: str, **values: object) -> None:
        safe_publish(self.pub_diag, diagnostic_array(self, level, 'io_module', message, self.rig.name, **values))

    # --- realtime loop (the cRIO loop) ----------------------------------------------------
    def loop(self):
        """Realtime: the cRIO loop (a generator run by node_common.Host); lockstep: none (message-driven)."""
        return self.run_realtime() if self.mode == 'realtime' else None

    def run_realtime(self):
        enter_loop(self, 'cRIO loop')
        while running():
            now_ns = time.time_ns()
            if self.latest_sensors is not None:
                vals = self._measure(self.latest_sensors)
                if vals is not None:
                    safe_publish(self.pub_meas, channels_msg(self.ch_meas, vals, now_ns))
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
                                            f'{self.rig.io.watchdog_ticks} ticks; coil at 0 V')
                    coil.append(held)
            if all(c is not None for c in coil):
                safe_publish(self.pub_coil, channels_msg(self.ch_coil, coil + self.latency, now_ns))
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
        lat = np.array(self.latencies[-5000:], dtype=float) / 1e6
        vals = {'loops': self.loops, 'missed_deadlines': self.missed_deadlines, 'saturations': self.saturations}
        if lat.size:
            vals.update(latency_p50_ms=f'{np.percentile(lat, 50):.3f}', latency_p99_ms=f'{np.percentile(lat, 99):.3f}',
                        latency_max_ms=f'{lat.max():.3f}')
        tripped = any(io.watchdog_tripped for io in self.io)
        self.diagnostics(2 if tripped else 0, 'watchdog tripped' if tripped else 'ok', **vals)


def main(args: list[str] | None = None) -> int:
    return run_node(IONode, args, spin=spin_by_mode)


if __name__ == '__main__':
    raise SystemExit(main())

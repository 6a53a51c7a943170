"""``./ehas bench --message-costs``: what one message costs in and between rclpy processes (issue 9).

The figures behind the composed containers' design (docs/timing.md, "Shared inputs, the recorder in the
container"), each beside its baseline in the same run:

* a raw publish of a 12-channel CDR JointState at ~2 kHz to readers in the same process (1, 12 taken each
  time, 12 never taken) and to one reader in another process (the rig's loopback UDP profile), with the
  takes' cost where they are taken;
* the recorder's MCAP write per message through mcap's own ``Writer.add_message`` and through
  :class:`~ehas_bringup.recording.mcap_fast.FastWriter`;
* twelve hosted valve controllers fed encoded samples directly (no DDS): each with its own codec against the
  process's shared codec (:func:`ehas_plant.runtime.channel_codec.shared_codec`).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

__all__ = ['message_costs']

_SUBSCRIBER = textwrap.dedent('''
    import sys, time, rclpy
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime.node_common import REALTIME_QOS
    rclpy.init()
    node = rclpy.create_node('message_cost_reader')
    node.create_subscription(JointState, '/ehas_bench/cost', lambda m: None, REALTIME_QOS, raw=True)
    end = time.monotonic() + float(sys.argv[1])
    print('UP', flush=True)
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
''')


def _publish_costs(context: Any, readers: int, take: bool, remote: bool, count: int) -> dict[str, float]:
    """us per publish (and per tick of takes) of one 12-channel sample, ``count`` samples 0.5 ms apart."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from ehas_plant.runtime.channel_codec import ChannelCodec
    from ehas_plant.runtime.node_common import REALTIME_QOS
    node = Node(f'message_cost_{readers}_{int(take)}_{int(remote)}', context=context)
    try:
        pub = node.create_publisher(JointState, '/ehas_bench/cost', REALTIME_QOS)
        subs = [node.create_subscription(JointState, '/ehas_bench/cost', lambda m: None, REALTIME_QOS, raw=True)
                for _ in range(readers)]
        want = readers + (1 if remote else 0)
        end = time.monotonic() + 20.0
        while pub.get_subscription_count() < want and time.monotonic() < end:
            time.sleep(0.05)
        if pub.get_subscription_count() < want:
            return {'error': f'{pub.get_subscription_count()} of {want} readers matched'}
        time.sleep(0.5)
        msg = ChannelCodec([f'valve{i:02d}/y' for i in range(12)], '/ehas_bench/cost').encode(0, [0.0] * 12)
        warm = count // 10
        t_pub = t_take = 0
        for k in range(count + warm):
            t0 = time.perf_counter_ns()
            pub.publish(msg)
            t1 = time.perf_counter_ns()
            if take:
                for s in subs:
                    s.handle.take_message(JointState, True)
            t2 = time.perf_counter_ns()
            if k >= warm:
                t_pub += t1 - t0
                t_take += t2 - t1
            time.sleep(0.0005)
        return {'publish_us': t_pub / count / 1e3, 'takes_us': t_take / count / 1e3}
    finally:
        node.destroy_node()


def _write_costs(count: int) -> dict[str, float]:
    from io import BytesIO

    from mcap.writer import Writer

    from ..recording.mcap_fast import FastWriter
    out: dict[str, float] = {}
    data = b'x' * 300
    for label, cls in (('library_add_message_us', Writer), ('fast_add_message_us', FastWriter)):
        w = cls(BytesIO(), chunk_size=65536)
        w.start('ros2', 'ehas-bench')
        schema = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b'')
        ids = [w.register_channel(f'/t{i}', 'cdr', schema) for i in range(16)]
        t = time.perf_counter_ns()
        for k in range(count):
            w.add_message(ids[k % 16], k, data, k, k)
        out[label] = (time.perf_counter_ns() - t) / count / 1e3
        w.finish()
    return out


def _controller_costs(context_args: list[str], ticks: int) -> dict[str, float]:
    """us per tick of twelve bench_bank valve controllers (osffpi) fed encoded samples directly."""
    import rclpy

    from ehas_control.controller_node import ValveControllerNode
    from ehas_plant.runtime.channel_codec import ChannelCodec, shared_codec
    from ehas_plant.runtime.node_common import TOPIC_DEMAND, TOPIC_MEASUREMENTS, demand_channels, measurement_channels
    rclpy.init(args=context_args)        # the default context: the rig nodes' own
    out: dict[str, float] = {}
    try:
        nodes = [ValveControllerNode(cli_args=['--ros-args', '-r', f'__node:=valve_controller_valve{i:02d}'],
                                     check_duplicate=False) for i in range(1, 13)]
        names = nodes[0].names
        enc_m = ChannelCodec(measurement_channels(names), TOPIC_MEASUREMENTS)
        enc_d = ChannelCodec(demand_channels(names), TOPIC_DEMAND)
        shared = (nodes[0].codec_meas, nodes[0].codec_dem)
        for label, own in (('own_codec_per_tick_us', True), ('shared_codec_per_tick_us', False)):
            for n in nodes:
                n.codec_meas, n.codec_dem = (ChannelCodec(enc_m.names, TOPIC_MEASUREMENTS),
                                             ChannelCodec(enc_d.names, TOPIC_DEMAND)) if own else shared
            t = 0
            for k in range(ticks + ticks // 10):
                now = time.time_ns()
                d = enc_d.encode(now, [0.001 * (k % 7)] * len(enc_d.names))
                m = enc_m.encode(now, [0.0005] * len(enc_m.names))
                t0 = time.perf_counter_ns()
                for n in nodes:
                    n._on_demand(d)
                for n in nodes:
                    n._on_measurement(m)
                if k >= ticks // 10:
                    t += time.perf_counter_ns() - t0
            out[label] = t / ticks / 1e3
        assert shared[0] is shared_codec(enc_m.names, TOPIC_MEASUREMENTS)
        for n in nodes:
            n.destroy_node()
    finally:
        rclpy.try_shutdown()
    return out


def message_costs(lines: list[str], count: int = 3000) -> dict[str, Any]:
    """Measure (see the module docstring); append the table to ``lines``; return the figures."""
    import rclpy
    from rclpy.context import Context

    from ehas_plant.rig.description import load_rig

    from ..bringup import DEFAULT_TRANSPORT, _node_specs, _write_params, effective_raw, transport_env
    res: dict[str, Any] = {}
    saved = dict(os.environ)
    try:
        with tempfile.TemporaryDirectory(prefix='ehas-message-costs-') as tmp:
            # the rig's transport (the loopback UDP profile), for this process and the reader
            base = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                                                 'LOCALHOST'))
            os.environ.update(transport_env(base, DEFAULT_TRANSPORT, Path(tmp)))
            ctx = Context()
            rclpy.init(context=ctx)
            try:
                sys.stderr.write('bench: message costs, publishes in one process ...\n')
                for key, readers, take in (('local_1_taken', 1, True), ('local_12_taken', 12, True),
                                           ('local_12_never_taken', 12, False)):
                    res[key] = _publish_costs(ctx, readers, take, False, count)
                sys.stderr.write('bench: message costs, a publish to another process ...\n')
                reader = subprocess.Popen([sys.executable, '-c', _SUBSCRIBER, str(10 + count * 0.002)],
                                          stdout=subprocess.PIPE, text=True, env=dict(os.environ))
                try:
                    reader.stdout.readline()
                    res['remote_1'] = _publish_costs(ctx, 0, False, True, count)
                    res['remote_1_local_1_taken'] = _publish_costs(ctx, 1, True, True, count)
                finally:
                    reader.kill()
                    reader.wait()
            finally:
                rclpy.try_shutdown(context=ctx)
            sys.stderr.write('bench: message costs, MCAP writes and twelve controllers ...\n')
            res['mcap_write'] = _write_costs(20 * count)
            rig = load_rig('bench_bank').with_overrides({'bank.valves': 12}).with_options(controller='osffpi')
            specs = _node_specs(rig, 'realtime', 0, Path(tmp) / 'x.mcap')
            params = Path(tmp) / 'params.yaml'
            _write_params(params, effective_raw(rig), specs)
            res['controllers_12'] = _controller_costs(['ehas_bench', '--ros-args', '--params-file', str(params)], count)
    finally:
        os.environ.clear()
        os.environ.update(saved)

    def f(d: dict[str, float], k: str) -> str:
        return f'{d[k]:.1f}' if k in d else d.get('error', 'n/a')
    lines += ['', 'message costs [us] (12-channel CDR JointState, raw, REALTIME_QOS, loopback UDP profile; '
                  f'{count} samples 0.5 ms apart):',
              f"  publish to 1 reader in this process:            {f(res['local_1_taken'], 'publish_us'):>6s} "
              f"(+ take {f(res['local_1_taken'], 'takes_us')})",
              f"  publish to 12 readers in this process:          {f(res['local_12_taken'], 'publish_us'):>6s} "
              f"(+ 12 takes {f(res['local_12_taken'], 'takes_us')})",
              f"  publish to 12 readers never taken:              {f(res['local_12_never_taken'], 'publish_us'):>6s}",
              f"  publish to 1 reader in another process:         {f(res['remote_1'], 'publish_us'):>6s}",
              f"  publish to it and 1 reader here:                {f(res['remote_1_local_1_taken'], 'publish_us'):>6s}",
              f"  MCAP write per 300-byte message: library {res['mcap_write']['library_add_message_us']:.2f}, "
              f"FastWriter {res['mcap_write']['fast_add_message_us']:.2f} "
              f"({res['mcap_write']['library_add_message_us'] / res['mcap_write']['fast_add_message_us']:.2f}x)",
              f"  twelve controllers per tick, fed directly: own codecs "
              f"{res['controllers_12']['own_codec_per_tick_us']:.1f}, shared codec "
              f"{res['controllers_12']['shared_codec_per_tick_us']:.1f} "
              f"({res['controllers_12']['own_codec_per_tick_us'] / res['controllers_12']['shared_codec_per_tick_us']:.2f}x)"]
    return res

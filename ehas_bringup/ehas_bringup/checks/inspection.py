"""Does inspecting the rig disturb it? A realtime run alone, then the same run with the genuine ``ros2 topic hz``
and ``ros2 topic echo`` on its 1 kHz topics (issue 11).

``./ehas bench --inspection`` (``ros2`` on PATH: the genuine ros2cli) runs the rig realtime ``repeats`` times
each way, alternating, so that both see the same machine. The tools start when the plant starts its clock,
each in the run's domain like a user's terminal: ``ros2 topic hz /ehas/sensors`` (which starts the domain's
``ros2`` daemon, stopped after the run) and ``ros2 topic echo /ehas/measurements`` (its output dropped). From each recording, for
the plant's loop (``/ehas/sensors`` stamps) and the I/O module's loop (``/ehas/measurements``): the largest
gap between consecutive samples and the missed ticks (expected over the recorded span minus recorded), with
the plant's own real-time factor and overruns (its ``run complete`` status). The targets (issue 11): with the
tools, max gap <= 3 ms and missed ticks <= 0.5 %, beside the same figures without them.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ehas_plant.errors import RigError
from ehas_plant.rig.description import Rig
from ehas_plant.runtime.topics import TOPIC_MEASUREMENTS, TOPIC_SENSORS

__all__ = ['TOOLS', 'loop_figures', 'inspection_bench', 'format_inspection', 'MAX_GAP_MS', 'MAX_MISSED_PCT']

#: the commands a user inspecting the rig runs (ros2cli 0.32.2), the topic last
TOOLS = (('topic', 'hz', TOPIC_SENSORS),
         ('topic', 'echo', '--no-daemon', '--spin-time', '3', '--no-lost-messages', TOPIC_MEASUREMENTS,
          'sensor_msgs/msg/JointState'))
#: issue 11: a realtime run with the tools keeps these
MAX_GAP_MS = 3.0
MAX_MISSED_PCT = 0.5


def loop_figures(mcap: Path, topic: str, tick: float, skip_s: float = 0.5) -> dict[str, float]:
    """Samples, largest gap [ms] and missed ticks [%] of ``topic``'s stamps in a realtime recording, after the
    first ``skip_s`` s (the tools' start: their discovery is part of what is measured, the graph's own
    start is not)."""
    from ..recording.mcap_reader import read_messages
    st = np.array(sorted(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                         for _t, _ty, _lt, m in read_messages(mcap, [topic])), dtype=np.int64)
    if st.size < 2:
        return {'samples': int(st.size), 'max_gap_ms': float('nan'), 'missed_pct': float('nan')}
    st = st[st >= st[0] + int(skip_s * 1e9)]
    gaps = np.diff(st) * 1e-6
    expected = int(round((st[-1] - st[0]) * 1e-9 / tick)) + 1
    return {'samples': int(st.size), 'max_gap_ms': float(gaps.max()),
            'missed_pct': 100.0 * max(0, expected - int(st.size)) / expected,
            'gaps_over_3ms': int((gaps > MAX_GAP_MS).sum())}


def _start_tools(ros2: str, env: dict[str, str], log_dir: Path) -> list[subprocess.Popen]:
    procs = []
    for i, args in enumerate(TOOLS):
        log = open(log_dir / f'tool_{i}_{args[1]}.log', 'wb')
        procs.append(subprocess.Popen([ros2, *args], stdout=subprocess.DEVNULL if args[1] == 'echo' else log,
                                      stderr=log, env=env, start_new_session=True))
    return procs


def _stop_tools(procs: list[subprocess.Popen]) -> list[int | None]:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout=10))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            codes.append(p.wait())
    return codes


def _one_run(rig: Rig, seconds: float, root: Path, with_tools: bool, ros2: str | None,
             transport: str | None = None, arrangement: str | None = None) -> dict[str, Any]:
    from ..bringup import CLOCK_STARTED_MARK, private_domain_id, run_graph
    from ..recording.mcap_reader import run_complete
    domain = private_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    tools: list[subprocess.Popen] = []
    stop = threading.Event()

    def watch() -> None:        # the tools start with the clock, as a user's would on a running rig
        while not stop.is_set():
            for log in root.glob('*/logs/*.log'):     # the plant's, or the container's that hosts it
                if CLOCK_STARTED_MARK in log.read_bytes():
                    tools.extend(_start_tools(ros2, env, log.parent))
                    return
            time.sleep(0.05)
    th = threading.Thread(target=watch, daemon=True)
    if with_tools:
        th.start()
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain)       # run_graph's private_domain_id() takes it
    try:
        res = run_graph(rig, mode='realtime', run_root=root, duration=seconds, progress=False, transport=transport,
                        arrangement=arrangement)
    finally:
        stop.set()
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old
        th.join(timeout=5) if with_tools else None
        codes = _stop_tools(tools)
        if with_tools:      # `ros2 topic hz` has no --no-daemon: it started the domain's daemon; stop it
            subprocess.run([ros2, 'daemon', 'stop'], env=env, capture_output=True, timeout=60)
    out: dict[str, Any] = {'tools': with_tools, 'run_dir': str(res.run_dir), 'problems': list(res.problems),
                           'tools_started': len(tools), 'tool_exit_codes': codes}
    if res.mcap.exists():
        out['plant'] = loop_figures(res.mcap, TOPIC_SENSORS, rig.timing.tick)
        out['io_module'] = loop_figures(res.mcap, TOPIC_MEASUREMENTS, rig.timing.tick)
        done = run_complete(res.mcap)
        if done is not None:
            out['realtime_factor'] = done['realtime_factor']
            out['overruns'] = done.get('overruns')
    return out


def inspection_bench(rig: Rig, seconds: float, root: Path, repeats: int = 2, progress: bool = True,
                     transport: str | None = None, arrangement: str | None = None) -> dict[str, Any]:
    """``repeats`` realtime runs without and with the tools, alternating (see the module docstring); the rig's
    nodes on ``transport`` (``bringup.TRANSPORTS``; the tools keep rmw_fastrtps' defaults), in ``arrangement``
    (None: the rig's ``graph.arrangement``)."""
    ros2 = shutil.which('ros2')
    if ros2 is None:
        raise RigError('--inspection needs the genuine ros2 command line on PATH (README, "The ros2 command line")')
    runs = []
    for i in range(repeats):
        for with_tools in (False, True):
            if progress:
                sys.stderr.write(f'inspection: run {len(runs) + 1} of {2 * repeats} '
                                 f'({"with" if with_tools else "without"} ros2 topic hz/echo, {seconds:g} s) ...\n')
            # each run its own folder: the watcher starts the tools on this run's clock, not an earlier one's
            sub = root / f'{len(runs) + 1:02d}_{"tools" if with_tools else "alone"}'
            sub.mkdir(parents=True, exist_ok=True)
            runs.append(_one_run(rig, seconds, sub, with_tools, ros2, transport, arrangement))
    load = os.getloadavg()
    from ..bringup import DEFAULT_TRANSPORT
    arrangement = arrangement or rig.graph.arrangement
    return {'rig': rig.name, 'seconds': seconds, 'repeats': repeats, 'transport': transport or DEFAULT_TRANSPORT,
            'arrangement': arrangement, 'runs': runs, 'load_average': load[:2],
            'targets': {'max_gap_ms': MAX_GAP_MS, 'missed_pct': MAX_MISSED_PCT},
            'text': format_inspection(runs, arrangement)}


def format_inspection(runs: list[dict[str, Any]], arrangement: str | None = None) -> str:
    lines = ['inspection (issue 11): realtime runs without and with `ros2 topic hz /ehas/sensors` + '
             '`ros2 topic echo /ehas/measurements`' + (f' ({arrangement})' if arrangement else ''),
             '| run | tools | plant max gap [ms] | plant missed [%] | io max gap [ms] | io missed [%] | '
             'real-time factor | within targets |', '|---|---|---|---|---|---|---|---|']
    for i, r in enumerate(runs, 1):
        if 'plant' not in r:
            lines.append(f"| {i} | {'yes' if r['tools'] else 'no'} | no recording: {'; '.join(r['problems'])} |")
            continue
        p, io = r['plant'], r['io_module']
        ok = all(x['max_gap_ms'] <= MAX_GAP_MS and x['missed_pct'] <= MAX_MISSED_PCT for x in (p, io))
        lines.append(f"| {i} | {'yes' if r['tools'] else 'no'} | {p['max_gap_ms']:.2f} | {p['missed_pct']:.3f} | "
                     f"{io['max_gap_ms']:.2f} | {io['missed_pct']:.3f} | {r.get('realtime_factor', float('nan')):.4f} | "
                     f"{'yes' if ok else 'no'} |")
    return '\n'.join(lines)

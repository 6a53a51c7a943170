"""A soak: one long realtime run of a rig with recording, watched every minute (issue 12).

``./ehas bench --soak MINUTES`` runs the rig realtime for MINUTES with the recorder on. A watcher samples,
once a ``period`` (60 s), the resident memory (VmRSS) of every node process of the run and the recording's
size on disk; after the run, the recording gives per minute the measurements taken, the missed ticks and the
largest gap between samples (the I/O loop's stamps). The verdict compares the last minutes with the first:
memory growth per node beyond ``growth_limit_mb`` over the run (the recorder: plus its MCAP index, which
grows with the file by design, :data:`RECORDER_INDEX_KB_PER_MB`), or a minute with no sample (a stuck node),
fails it. Figures go to docs/timing.md.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ehas_plant.rig.description import Rig
from ehas_plant.runtime.topics import TOPIC_MEASUREMENTS

__all__ = ['RECORDER_INDEX_KB_PER_MB', 'SoakReport', 'format_soak', 'judge', 'memory_bounds', 'soak']

_NODES = ('recorder', 'io_module', 'valve_controller', 'motion_planner', 'plant', 'rig_container',
          'forward_kinematics')


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _node_of(cmd: str) -> str | None:
    """The node executable a process runs (``.../lib/ehas_plant/io_module --ros-args ...``), None otherwise."""
    for token in cmd.split()[:3]:
        if os.path.basename(token) in _NODES:
            return os.path.basename(token)
    return None


@dataclass
class SoakReport:
    minutes: float
    samples: list[dict[str, Any]] = field(default_factory=list)      # one per period: t, rss per node, mcap size
    per_minute: list[dict[str, Any]] = field(default_factory=list)   # from the recording
    problems: list[str] = field(default_factory=list)
    growth_mb: dict[str, float] = field(default_factory=dict)
    bounds_mb: dict[str, float] = field(default_factory=dict)        # each node's allowed growth (judge)
    verdict: str = ''

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _watch(run_root: Path, period: float, stop: threading.Event, out: list[dict[str, Any]]) -> None:
    from .stress import processes_of_run
    t0 = time.monotonic()
    while not stop.wait(period if out else 5.0):
        dirs = sorted(run_root.glob('*/'), key=lambda p: p.stat().st_mtime)
        if not dirs:
            continue
        run_dir = dirs[-1]
        rss: dict[str, float] = {}
        for pid, cmd in processes_of_run(-1, str(run_dir)):
            n = _node_of(cmd)
            v = _rss_mb(pid)
            if n and v is not None and 'python' in cmd.split()[0]:
                rss[n] = round(rss.get(n, 0.0) + v, 1)
        mcap = run_dir / 'run.mcap'
        out.append({'t_s': round(time.monotonic() - t0, 1), 'rss_mb': rss,
                    'mcap_mb': round(mcap.stat().st_size / 2**20, 2) if mcap.exists() else 0.0})


def _per_minute(mcap: Path, tick: float) -> list[dict[str, Any]]:
    from ..recording.mcap_reader import read_raw_messages
    import struct
    st = np.array([struct.unpack_from('<iI', m.data, 4) for m in read_raw_messages(mcap, [TOPIC_MEASUREMENTS])],
                  dtype=np.int64)
    if st.size == 0:
        return []
    t = (st[:, 0] * 10**9 + st[:, 1]) * 1e-9
    t = t - t[0]
    rows = []
    for m in range(int(t[-1] // 60) + 1):
        sel = t[(t >= 60 * m) & (t < 60 * (m + 1))]
        span = min(60.0, t[-1] - 60 * m)
        expected = int(round(span / tick))
        gaps = np.diff(sel) if sel.size > 1 else np.array([0.0])
        rows.append({'minute': m + 1, 'samples': int(sel.size), 'missed_ticks': max(0, expected - int(sel.size)),
                     'max_gap_ms': round(float(gaps.max()) * 1e3, 2)})
    return rows


def soak(rig: Rig, minutes: float, run_root: Path, *, period: float = 60.0,
         growth_limit_mb: float = 20.0) -> SoakReport:
    """Run ``rig`` realtime for ``minutes`` with recording and watch it (see the module docstring)."""
    from ..bringup import run_graph
    rep = SoakReport(minutes)
    stop = threading.Event()
    w = threading.Thread(target=_watch, args=(run_root, period, stop, rep.samples), daemon=True)
    w.start()
    sys.stderr.write(f'soak: {rig.name} realtime for {minutes:g} min, memory and recording every {period:g} s\n')
    try:
        res = run_graph(rig, mode='realtime', duration=minutes * 60.0, run_root=run_root, progress=False)
    finally:
        stop.set()
        w.join(10)
    rep.problems = list(res.problems)
    if res.mcap.exists():
        rep.per_minute = _per_minute(res.mcap, rig.timing.tick)
    judge(rep, period, growth_limit_mb)
    return rep


#: [kB per MB recorded] the recorder's memory that grows with its file by design: the MCAP summary (one chunk
#: index per chunk, written at close) is kept until the file is closed. Measured: 14.3 kB/MB at the default
#: 64 KiB chunks (``Rosbag2McapWriter``, 112 MB of 250-byte messages under tracemalloc; 4.1 kB/MB at 1 MiB),
#: 12.6-14.5 kB/MB over the 30-minute soak (docs/timing.md, "A 30-minute soak")
RECORDER_INDEX_KB_PER_MB = 16.0


def memory_bounds(growth_limit_mb: float, recorded_mb: float) -> dict[str, float]:
    """The growth each node may show over a soak [MB]: ``growth_limit_mb``, and for the recorder (alone or in
    a container that hosts it) that plus :data:`RECORDER_INDEX_KB_PER_MB` per MB recorded."""
    index = RECORDER_INDEX_KB_PER_MB * max(0.0, recorded_mb) / 1000.0
    return {'any': growth_limit_mb, 'recorder': growth_limit_mb + index}


def judge(rep: SoakReport, period: float, growth_limit_mb: float) -> None:
    """``rep.growth_mb`` (from the first sample a period into the run: the start-up's imports and compiled
    kernels are loaded by then, to the last), ``rep.bounds_mb`` and ``rep.verdict``: a node over its bound
    (:func:`memory_bounds`), a minute without a sample (a stuck node) or a run problem fails the soak."""
    full = [s for s in rep.samples if s['rss_mb'] and s['t_s'] >= period]
    recorded = 0.0
    if len(full) >= 2:
        first, last = full[0]['rss_mb'], full[-1]['rss_mb']
        rep.growth_mb = {n: round(last[n] - first[n], 1) for n in first if n in last}
        recorded = float(full[-1].get('mcap_mb', 0.0)) - float(full[0].get('mcap_mb', 0.0))
    bounds = memory_bounds(growth_limit_mb, recorded)
    # the process that holds the recorder's index: its own, or (composed-all) the container that hosts it
    hosts_recorder = {'recorder'} if 'recorder' in rep.growth_mb else {'rig_container'}
    rep.bounds_mb = {n: round(bounds['recorder'] if n in hosts_recorder else bounds['any'], 1) for n in rep.growth_mb}
    bad = [n for n, g in rep.growth_mb.items() if g > rep.bounds_mb[n]]
    stuck = [r['minute'] for r in rep.per_minute if r['samples'] == 0]
    rep.verdict = 'ok' if not (bad or stuck or rep.problems) else \
        (f"memory growth over the bound ({', '.join(f'{n} {rep.growth_mb[n]:g} > {rep.bounds_mb[n]:g} MB' for n in bad)}); "
         f"minutes without a sample: {stuck}; {rep.problems}")


def format_soak(rep: SoakReport) -> str:
    lines = [f'soak {rep.minutes:g} min: {rep.verdict}', '', '| minute | samples | missed ticks | max gap [ms] |',
             '|---|---|---|---|']
    lines += [f"| {r['minute']} | {r['samples']} | {r['missed_ticks']} | {r['max_gap_ms']} |" for r in rep.per_minute]
    lines += ['', '| t [s] | recording [MB] | RSS per node [MB] |', '|---|---|---|']
    lines += [f"| {s['t_s']} | {s['mcap_mb']} | " + ', '.join(f'{n} {v}' for n, v in sorted(s['rss_mb'].items())) + ' |'
              for s in rep.samples]
    lines.append('growth first -> last sample [MB] (bound): ' + ', '.join(
        f'{n} {g:+.1f} ({rep.bounds_mb.get(n, float("nan")):g})' for n, g in rep.growth_mb.items()))
    return '\n'.join(lines)

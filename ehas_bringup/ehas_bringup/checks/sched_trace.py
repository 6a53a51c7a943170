"""Read a `perf` scheduler trace of a realtime run: which real-time threads waited for a CPU, for how long, and
what ran there meanwhile (issue 11; docs/timing.md, "Session 20").

Record with ``perf record -e sched:sched_switch -e sched:sched_wakeup -a -o FILE -- sleep S`` beside a run, then
``python -m ehas_bringup.checks.sched_trace FILE [--min-ms 1.0] [--top 12] [--shares 1.0]``:

* every wait of a real-time thread (kernel priority < 100) from its wake-up, or from its preemption while
  runnable, to its next switch-in, longest first, with the tasks that ran on its CPU meanwhile (``comm:prio ms``).
  A normal task (prio >= 100) in that list ran in front of a runnable real-time thread: the kernel's reserve
  for starved normal tasks, or a task the kernel would not preempt;
* with ``--shares W``: per CPU and window of W s, the shares of real-time threads, normal tasks and idle.

A wait is measured inside the guest: a vCPU its host took away does not show as one.
"""
from __future__ import annotations

import argparse
import collections
import re
import subprocess
from typing import Any, Iterable

__all__ = ['read_events', 'rt_waits', 'cpu_shares', 'main']

_SWITCH = re.compile(r'\[(\d+)\]\s+([\d.]+):\s+sched:sched_switch:\s+prev_comm=(.*?) prev_pid=(\d+) prev_prio=(\d+) '
                     r'prev_state=(\S+) ==> next_comm=(.*?) next_pid=(\d+) next_prio=(\d+)')
_WAKEUP = re.compile(r'\[(\d+)\]\s+([\d.]+):\s+sched:sched_wakeup:\s+comm=(.*?) pid=(\d+) prio=(\d+) '
                     r'target_cpu=(\d+)')
#: kernel priorities below this are real-time (SCHED_FIFO/RR 99..1 -> 0..98)
RT_PRIO = 100


def read_events(path: str) -> list[tuple]:
    """The trace's events in order: ('switch', cpu, t, prev_comm, prev_pid, prev_prio, prev_state, next_comm,
    next_pid, next_prio) and ('wakeup', cpu, t, comm, pid, prio, target_cpu)."""
    text = subprocess.run(['perf', 'script', '-i', path, '-F', 'cpu,time,event,trace'], capture_output=True,
                          text=True, check=True).stdout
    return list(parse_lines(text.splitlines()))


def parse_lines(lines: Iterable[str]):
    for line in lines:
        m = _SWITCH.search(line)
        if m:
            yield ('switch', int(m[1]), float(m[2]), m[3], int(m[4]), int(m[5]), m[6], m[7], int(m[8]), int(m[9]))
            continue
        m = _WAKEUP.search(line)
        if m:
            yield ('wakeup', int(m[1]), float(m[2]), m[3], int(m[4]), int(m[5]), int(m[6]))


def _slices(events: list[tuple]) -> dict[int, list[tuple[float, float, str, int]]]:
    """Per CPU: (start, end, comm, prio) of what ran."""
    running: dict[int, tuple[str, int, float]] = {}
    out: dict[int, list[tuple[float, float, str, int]]] = collections.defaultdict(list)
    for ev in events:
        if ev[0] != 'switch':
            continue
        cpu, t = ev[1], ev[2]
        if cpu in running:
            comm, prio, since = running[cpu]
            out[cpu].append((since, t, comm, prio))
        running[cpu] = (ev[7], ev[9], t)
    return out


def rt_waits(events: list[tuple], min_s: float = 1e-3) -> list[dict[str, Any]]:
    """Real-time threads' waits for a CPU of at least ``min_s``, longest first (module docstring)."""
    if not events:
        return []
    t0 = events[0][2]
    pending: dict[int, tuple[float, int, str, int]] = {}
    waits = []
    for ev in events:
        if ev[0] == 'wakeup':
            _, cpu, t, comm, pid, prio, target = ev
            if prio < RT_PRIO:
                pending.setdefault(pid, (t, target, comm, prio))
            continue
        _, cpu, t, pcomm, ppid, pprio, pstate, ncomm, npid, nprio = ev
        if npid in pending:
            tw, c, comm, prio = pending.pop(npid)
            if t - tw >= min_s:
                waits.append({'thread': comm, 'prio': prio, 'at_s': tw - t0, 'wait_ms': 1e3 * (t - tw), 'cpu': c,
                              'ran_on': cpu, '_from': tw, '_to': t})
        if pstate.startswith('R') and pprio < RT_PRIO and ppid != 0:
            pending[ppid] = (t, cpu, pcomm, pprio)          # preempted while runnable: waits from now
    slices = _slices(events)
    for w in waits:
        who: collections.Counter = collections.Counter()
        for s0, s1, comm, prio in slices.get(w['cpu'], ()):
            overlap = min(s1, w['_to']) - max(s0, w['_from'])
            if overlap > 0:
                who[f'{comm}:{prio}'] += 1e3 * overlap
        w['meanwhile_ms'] = dict(who.most_common(6))
        del w['_from'], w['_to']
    return sorted(waits, key=lambda w: -w['wait_ms'])


def cpu_shares(events: list[tuple], window_s: float = 1.0) -> list[dict[str, Any]]:
    """Per CPU and window: the shares [%] of real-time threads, normal tasks and idle, and the largest users."""
    if not events:
        return []
    t0 = events[0][2]
    acc: dict[tuple[int, int], collections.Counter] = collections.defaultdict(collections.Counter)
    for cpu, runs in _slices(events).items():
        for a, b, comm, prio in runs:
            while a < b:
                w = int((a - t0) / window_s)
                e = min(b, t0 + (w + 1) * window_s)
                kind = 'idle' if comm.startswith('swapper') else ('rt' if prio < RT_PRIO else 'normal')
                acc[(cpu, w)][kind] += e - a
                if kind != 'idle':
                    acc[(cpu, w)][f'{kind}:{comm}'] += e - a
                a = e
    rows = []
    for (cpu, w), c in sorted(acc.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        pct = {k: 100.0 * v / window_s for k, v in c.items()}
        rows.append({'t_s': w * window_s, 'cpu': cpu, 'rt': pct.get('rt', 0.0), 'normal': pct.get('normal', 0.0),
                     'idle': pct.get('idle', 0.0),
                     'top': {k: v for k, v in sorted(pct.items(), key=lambda kv: -kv[1]) if ':' in k and v >= 5.0}})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m ehas_bringup.checks.sched_trace', description=__doc__.split('\n')[0])
    p.add_argument('perf_data')
    p.add_argument('--min-ms', type=float, default=1.0, help='list waits of at least this long (1.0)')
    p.add_argument('--top', type=int, default=12, help='how many waits (12)')
    p.add_argument('--shares', type=float, metavar='W', help='also the per-CPU shares in windows of W s')
    args = p.parse_args(argv)
    events = read_events(args.perf_data)
    waits = rt_waits(events, args.min_ms * 1e-3)
    print(f'{len(waits)} waits of a real-time thread for a CPU of at least {args.min_ms:g} ms')
    for w in waits[:args.top]:
        print(f"{w['wait_ms']:7.2f} ms  {w['thread']}:{w['prio']} at {w['at_s']:8.3f} s on cpu{w['cpu']}; meanwhile "
              + ', '.join(f'{k} {v:.2f}' for k, v in w['meanwhile_ms'].items()))
    if args.shares:
        for r in cpu_shares(events, args.shares):
            print(f"{r['t_s']:6.1f} s cpu{r['cpu']}: real-time {r['rt']:5.1f} %, normal {r['normal']:5.1f} %, idle "
                  f"{r['idle']:5.1f} %  " + ', '.join(f'{k} {v:.0f}' for k, v in r['top'].items()))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""What this machine's scheduler does to a 1 kHz real-time loop, apart from the rig (issue 11; `./ehas bench --machine`).

Two measurements, each with its baseline in the same run:

* **The kernel's reserve for normal tasks.** A SCHED_FIFO busy loop and a normal task on one CPU: the normal
  task records each stretch it gets. A kernel with the fair server (Linux 6.12+, 50 ms a second by default)
  gives it ~50 ms once a second against the real-time loop, which the loop then loses in one piece; with
  RT throttling off (``sched_rt_runtime_us = -1``) as well. Where normal tasks starve beside the rig (a tool
  that wants more than the real-time threads leave), this is what takes 1 kHz periods from the rig.
* **A saturated guest.** A SCHED_FIFO loop at 1 kHz with 0.3 ms of work a period (the rig's duty) on one CPU,
  alone, beside a normal-priority busy process on its own CPU, and beside one on every CPU: its lateness past
  each deadline, and the guest's steal time (``/proc/stat``). Within one kernel, a real-time loop that leaves
  70 % of its CPU free is not delayed by normal tasks; a virtual machine whose vCPUs are both kept busy can
  still be descheduled by its host for milliseconds, which no priority inside it prevents.

Both need the right to take SCHED_FIFO (root); without it they say so and measure nothing.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Any

__all__ = ['machine_bench', 'format_machine', 'steal_ms']

#: the loop's work in each 1 ms period [s] (a process-per-node rig node uses 0.3-0.4 of a core)
LOOP_WORK_S = 0.3e-3
#: lateness past a deadline counted as a stall [s]
STALL_S = 1e-3

_FIFO_HOG = '''
import os, sys, time
os.sched_setaffinity(0, {{{cpu}}})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
end = time.monotonic() + {seconds}
while time.monotonic() < end:
    pass
'''

_LOOP = '''
import json, os, time
os.sched_setaffinity(0, {{{cpu}}})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(70))
late, worst, n = [], 0.0, 0
start = nxt = time.monotonic()
end = start + {seconds}
while nxt < end:
    nxt += 1e-3
    d = nxt - time.monotonic()
    if d > 0:
        time.sleep(d)
    lag = time.monotonic() - nxt
    n += 1
    worst = max(worst, lag)
    if lag > {stall}:
        late.append(round(nxt - start, 4))
    busy = time.perf_counter() + {work}
    while time.perf_counter() < busy:
        pass
print(json.dumps({{'periods': n, 'max_late_ms': 1e3 * worst, 'late_periods': len(late), 'late_at_s': late[:50]}}))
'''

_BUSY = 'import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n'


def steal_ms() -> float | None:
    """The guest's steal time so far over all CPUs [ms] (``/proc/stat``), None where it is not kept."""
    try:
        with open('/proc/stat') as f:
            fields = f.readline().split()
        return 1e3 * int(fields[8]) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None


def _fifo_allowed() -> bool:
    try:
        probe = subprocess.run([sys.executable, '-c', 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, '
                                'os.sched_param(1))'], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def fair_server_share(cpu: int, seconds: float) -> dict[str, Any]:
    """A normal task beside a SCHED_FIFO busy loop on ``cpu``: the stretches it ran [ms] and when [s]."""
    hog = subprocess.Popen([sys.executable, '-c', _FIFO_HOG.format(cpu=cpu, seconds=seconds + 5.0)])
    before = os.sched_getaffinity(0)
    try:
        time.sleep(0.2)
        os.sched_setaffinity(0, {cpu})
        stretches: list[tuple[float, float]] = []
        start = last = run0 = time.perf_counter()
        while last - start < seconds:
            now = time.perf_counter()
            if now - last > 1e-3:                        # this task did not run for over 1 ms
                stretches.append((run0 - start, last - run0))
                run0 = now
            last = now
        stretches.append((run0 - start, last - run0))
    finally:
        os.sched_setaffinity(0, before)
        hog.kill()
        hog.wait()
    ran = sum(d for _, d in stretches)
    return {'cpu': cpu, 'seconds': seconds, 'ran_ms': 1e3 * ran, 'stretches': len(stretches),
            'largest_ms': 1e3 * max(d for _, d in stretches),
            'first': [(round(t, 3), round(1e3 * d, 2)) for t, d in stretches[:8]]}


def loop_lateness(cpu: int, seconds: float, busy_cpus: tuple[int, ...] = ()) -> dict[str, Any]:
    """A 1 kHz SCHED_FIFO loop (:data:`LOOP_WORK_S` a period) on ``cpu``, beside a normal busy process on each
    of ``busy_cpus``: its lateness and the guest's steal time over the run."""
    hogs = [subprocess.Popen(['taskset', '-c', str(c), sys.executable, '-c', _BUSY.format(seconds=seconds + 1.0)])
            for c in busy_cpus]
    try:
        time.sleep(0.3 if hogs else 0.0)
        s0 = steal_ms()
        out = subprocess.run([sys.executable, '-c', _LOOP.format(cpu=cpu, seconds=seconds, stall=STALL_S,
                                                                 work=LOOP_WORK_S)],
                             capture_output=True, text=True, timeout=seconds + 30)
        s1 = steal_ms()
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    if out.returncode != 0:
        raise RuntimeError(f'the loop failed: {out.stderr.strip()[-300:]}')
    res = json.loads(out.stdout)
    res.update(cpu=cpu, busy_cpus=list(busy_cpus),
               steal_ms=None if s0 is None or s1 is None else s1 - s0)
    return res


def machine_bench(seconds: float = 10.0, progress: bool = True) -> dict[str, Any]:
    """Both measurements (module docstring); ``seconds`` per loop run (the fair-server probe takes 3 s)."""
    ncpu = len(os.sched_getaffinity(0))
    if not _fifo_allowed():
        return {'fifo_allowed': False, 'text': 'machine: SCHED_FIFO is not allowed here (not root): nothing measured'}
    cpu = ncpu - 1
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    say(f'machine: a normal task beside a SCHED_FIFO busy loop on CPU {cpu}, 3 s ...')
    fair = fair_server_share(cpu, 3.0)
    say(f'machine: a 1 kHz SCHED_FIFO loop on CPU 0 alone, {seconds:g} s ...')
    alone = loop_lateness(0, seconds)
    say(f'machine: the same loop beside a normal busy process on its own CPU, {seconds:g} s ...')
    own = loop_lateness(0, seconds, (0,))
    say(f'machine: the same loop beside a normal busy process on each of the {ncpu} CPUs, {seconds:g} s ...')
    busy = loop_lateness(0, seconds, tuple(range(ncpu)))
    res: dict[str, Any] = {'fifo_allowed': True, 'cpus': ncpu, 'fair_server': fair, 'loop_alone': alone,
                           'loop_beside_busy_own_cpu': own, 'loop_beside_busy_cpus': busy}
    res['text'] = format_machine(res)
    return res


def format_machine(res: dict[str, Any]) -> str:
    f, a, o, b = res['fair_server'], res['loop_alone'], res['loop_beside_busy_own_cpu'], res['loop_beside_busy_cpus']
    steal = (lambda r: 'not kept' if r['steal_ms'] is None else f"{r['steal_ms']:.0f} ms")
    lines = [
        f"machine (issue 11): what the scheduler does to a real-time loop here ({res['cpus']} CPUs)",
        f"- a normal task beside a SCHED_FIFO busy loop on CPU {f['cpu']}: ran {f['ran_ms']:.1f} ms of "
        f"{1e3 * f['seconds']:.0f} in {f['stretches']} stretches (largest {f['largest_ms']:.1f} ms; "
        'at [s, ms]: ' + ', '.join(f'{t:g}/{d:g}' for t, d in f['first']) + ')',
        '  (~50 ms once a second: the kernel reserves that share for starved normal tasks, taken from the '
        'real-time threads in one piece)',
        '| 1 kHz SCHED_FIFO loop, 0.3 ms a period | periods | max lateness [ms] | periods > 1 ms late | steal |',
        '|---|---|---|---|---|',
        f"| alone | {a['periods']} | {a['max_late_ms']:.2f} | {a['late_periods']} | {steal(a)} |",
        f"| beside a normal busy process on its own CPU | {o['periods']} | {o['max_late_ms']:.2f} | "
        f"{o['late_periods']} | {steal(o)} |",
        f"| beside a normal busy process on each CPU | {b['periods']} | {b['max_late_ms']:.2f} | "
        f"{b['late_periods']} | {steal(b)} |",
    ]
    return '\n'.join(lines)

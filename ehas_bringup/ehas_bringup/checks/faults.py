"""Faults injected into a running graph, and what the rig did, measured from its recording (issue 12).

A fault is a signal to one node's process ``delay`` s after the plant starts its clock: SIGKILL (the node
is gone) or SIGSTOP for ``pause`` s then SIGCONT (a stalled node). For each, from the run's MCAP:

* **ticks to safe**: from the last input the valves' chain had before the fault to the first 0 V on every
  valve (realtime; stamps / tick), by the watchdog that should act:

  - valve_controller gone: the I/O module's command watchdog (``io.watchdog_ticks``), first all-0 V
    ``/ehas/coil`` after the last command;
  - motion_planner gone: the controller's demand watchdog (``io.watchdog_ticks``), first 0 V command after
    the last demand;
  - plant gone: the I/O module's sensor watchdog (``io.watchdog_ticks``), first all-0 V coil after the last
    sensor sample;
  - io_module gone: the emulated valve amplifiers' output watchdog (``io.output_watchdog_ticks``), the
    plant's ``output watchdog`` status after the last coil message;

  in lockstep no tick advances without the coil voltage of that tick, so the plant never runs a tick on a
  stale command: the figure is the number of plant ticks recorded after the last coil (0 expected);
* **bringup**: the problems it reported (the dead node named), whether the run completed;
* **recording**: complete (summary and index) or not, and the messages it kept (after ``repair`` where the
  writer was killed).

:func:`run_fault` runs one, :func:`fault_table` every default one, ``./ehas faults`` prints the table
(``docs/reliability.md``).
"""
from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ehas_plant.rig.description import Rig
from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_SENSORS, command_topic

__all__ = ['DEFAULT_FAULTS', 'FaultResult', 'run_fault', 'measure', 'fault_table', 'format_table', 'held_rate']

#: (node, signal, mode) tried by default
DEFAULT_FAULTS: tuple[tuple[str, str, str], ...] = tuple(
    (node, sig, mode) for mode in ('realtime', 'lockstep')
    for node, sig in (('valve_controller', 'KILL'), ('io_module', 'KILL'), ('motion_planner', 'KILL'),
                      ('plant', 'KILL'), ('recorder', 'KILL'), ('valve_controller', 'STOP'))
    if not (mode == 'lockstep' and sig == 'STOP'))


@dataclass
class FaultResult:
    node: str
    signal: str
    mode: str
    ok: bool                                  # the run completed (only a stopped node may let it)
    problems: list[str]
    ticks_to_safe: int | None                 # see the module docstring; None: not reached / not measurable
    safe_by: str                              # which watchdog (or 'no tick advances' in lockstep)
    recording_complete: bool
    messages_kept: int
    repaired: bool = False
    notes: list[str] = field(default_factory=list)
    #: realtime: :func:`held_rate` of the plant's loop before the fault (1.0: it held 1 kHz and the recorder
    #: kept every sample; well below: an overloaded machine, where the watchdogs' figures say more about the
    #: load than about the rig)
    held_rate: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def node_processes(node: str, run_dir: Path) -> list[int]:
    """The pids of ``node``'s own process in the run under ``run_dir`` (not its ``ros2 run`` wrapper).

    A node's process runs the executable named after it (``.../lib/<package>/<node>``) or carries
    ``__node:=<node>`` (a controller of a several-valve rig), with the run's params file on its command line. A
    pattern such as ``plant.*<run_dir>`` would also match ``.../ehas_plant/lib/ehas_plant/io_module``; the
    wrapper (``ros2 run <package> <node>``) names the node without a path, so it is not matched."""
    found = []
    here = str(run_dir)
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / 'cmdline').read_bytes().decode(errors='replace').split('\0')
        except OSError:
            continue
        if not any(here in a for a in argv) or (len(argv) > 2 and 'run' in argv and 'ros2' in ' '.join(argv[:2])):
            continue
        named = f'__node:={node}' in argv
        executable = any('/' in a and a.rsplit('/', 1)[1] == node for a in argv[:2])
        if named or (executable and not any(a.startswith('__node:=') for a in argv)):
            found.append(int(proc.name))
    return found


def _signal(pid: int, sig: int) -> None:
    import os
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def _send_after_start(run_root: Path, node: str, sig: str, delay: float, pause: float, out: dict) -> threading.Thread:
    """A thread that signals ``node``'s process of the run under ``run_root`` once the plant started its clock."""
    from ..bringup import CLOCK_STARTED_MARK

    def act() -> None:
        end = time.monotonic() + 300
        while time.monotonic() < end:
            for log in run_root.glob('*/logs/*.log'):
                if log.name in ('plant.log', 'rig_container.log') and CLOCK_STARTED_MARK in log.read_bytes():
                    time.sleep(delay)
                    pids = node_processes(node, log.parent.parent)
                    out['t_ns'] = time.time_ns()
                    out['pids'] = pids
                    for pid in pids:
                        _signal(pid, signal.SIGKILL if sig == 'KILL' else signal.SIGSTOP)
                    if sig == 'STOP':
                        time.sleep(pause)
                        for pid in pids:
                            _signal(pid, signal.SIGCONT)
                    out['done'] = bool(pids)
                    return
            time.sleep(0.05)
    t = threading.Thread(target=act, daemon=True)
    t.start()
    return t


def _stamps(mcap: Path, topic: str) -> list[tuple[int, list[float]]]:
    from ..recording.mcap_reader import read_messages
    out = []
    for _t, _ty, _lt, msg in read_messages(mcap, [topic]):
        out.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, list(msg.position)))
    return out


def held_rate(mcap: Path, tick: float, before_ns: int, topics: tuple[str, ...] = (TOPIC_SENSORS,)) -> float | None:
    """How well the rig held real time before ``before_ns`` (a fault): per loop of ``topics`` (the plant's
    ``/ehas/sensors``; the I/O module's ``/ehas/measurements``), the samples recorded over the ticks their span
    holds; the smallest (1.0: the loops kept every tick and the recorder every sample). None: too few samples.

    The watchdogs' tick counts (what :func:`measure` reads) are the counting loop's own, right however fast it
    runs: the faults need the plant to hold (its sensor stream is what stops). A figure in wall time between
    stamps (the cut link's) needs the counting loop, the I/O module's, to hold too."""
    rates = []
    for topic in topics:
        st = [s for s, _ in _stamps(mcap, topic) if s < before_ns]
        if len(st) < 2:
            return None
        rates.append((len(st) - 1) / max(1.0, (st[-1] - st[0]) / (tick * 1e9)))
    return min(rates)


def _first_zero_after(msgs: list[tuple[int, list[float]]], after: int, n: int | None = None) -> int | None:
    for stamp, vals in msgs:
        if stamp > after and all(v == 0.0 for v in (vals[:n] if n else vals)):
            return stamp
    return None


def measure(rig: Rig, mcap: Path, node: str, mode: str) -> tuple[int | None, str, list[str]]:
    """(ticks to safe, by what, notes) of a run whose ``node`` was stopped, from its recording."""
    from ..recording.mcap_reader import read_messages
    tick_ns = int(round(rig.timing.tick * 1e9))
    names = [a.name for a in rig.actuators]
    coil = _stamps(mcap, TOPIC_COIL)
    if mode == 'lockstep':
        from ehas_plant.runtime.topics import TOPIC_PLANT_STATE
        state = _stamps(mcap, TOPIC_PLANT_STATE)
        if not coil or not state:
            return None, 'no tick advances', ['nothing recorded']
        last_coil = coil[-1][0] // tick_ns
        after = sum(1 for s, _ in state if s // tick_ns > last_coil + 1)
        return after, 'no tick advances', [f'last coil tick {last_coil}, last plant tick {state[-1][0] // tick_ns}']
    # realtime: the watchdog that should act, its own report on /diagnostics (the ticks it counted, the stamp
    # of the last input it had, the trip time), and the safe output after it in the recording
    kind, by, out_topic = {
        'valve_controller': ('command', f'io_module command watchdog ({rig.io.watchdog_ticks} ticks)', TOPIC_COIL),
        'motion_planner': ('demand', f'valve_controller demand watchdog ({rig.io.watchdog_ticks} ticks)',
                           command_topic(names[0])),
        'plant': ('sensor', f'io_module sensor watchdog ({rig.io.watchdog_ticks} ticks)', TOPIC_COIL),
        'io_module': ('output', f'plant output watchdog ({rig.io.output_watchdog_ticks} ticks)', None),
    }.get(node, (None, '', None))
    if kind is None:
        return None, '', []
    trip = None
    for _t, _ty, _lt, msg in read_messages(mcap, ['/diagnostics']):
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            if vals.get('watchdog') == kind and trip is None:
                trip = vals
    if trip is None:
        return None, by, ['the watchdog did not trip before the run ended']
    ticks, last, at = int(trip['ticks']), int(trip['last_input_ns']), int(trip['stamp_ns'])
    notes = [f'{(at - last) * 1e-6:.1f} ms wall from the last input to the trip']
    if out_topic is not None:
        safe = _first_zero_after(_stamps(mcap, out_topic), at - tick_ns, len(names) if out_topic == TOPIC_COIL else 1)
        notes.append('0 V recorded after the trip' if safe is not None else 'no 0 V recorded after the trip')
        if safe is None:
            return None, by, notes
    return ticks, by, notes


def run_fault(rig: Rig, node: str, sig: str, mode: str, run_root: Path, *, delay: float = 2.5,
              pause: float = 0.2, seconds: float = 6.0) -> FaultResult:
    """Run ``rig`` (realtime: ``seconds`` s; lockstep: its cycles), signal ``node`` after ``delay`` s, measure."""
    from ..bringup import run_graph
    from ..recording.mcap_reader import is_complete, summary
    out: dict[str, Any] = {}
    t = _send_after_start(run_root, node, sig, delay, pause, out)
    res = run_graph(rig, mode=mode, run_root=run_root, progress=False,
                    duration=seconds if mode == 'realtime' else None)
    t.join(timeout=5)
    notes = [] if out.get('done') else ["the signal was not sent (the clock did not start in time, or no process of "
                                        f"{node!r} was found)"]
    complete = res.mcap.exists() and is_complete(res.mcap)
    repaired = False
    if res.mcap.exists() and not complete:
        from ..recording.mcap_repair import repair
        repaired_path = res.mcap.with_name('repaired.mcap')
        repair(res.mcap, repaired_path)
        mcap = repaired_path
        repaired = True
    else:
        mcap = res.mcap
    kept = summary(mcap)['message_count'] if mcap.exists() else 0
    ticks, by, more = measure(rig, mcap, node, mode) if mcap.exists() else (None, '', ['no recording'])
    held = held_rate(mcap, rig.timing.tick, out['t_ns']) if mode == 'realtime' and mcap.exists() and out.get('t_ns') \
        else None
    return FaultResult(node, sig, mode, res.ok, list(res.problems), ticks, by, complete, kept, repaired,
                       notes + more, held)


def fault_table(rig: Rig, run_root: Path, faults=DEFAULT_FAULTS, progress: bool = True) -> list[FaultResult]:
    rows = []
    for i, (node, sig, mode) in enumerate(faults):
        if progress:
            import sys
            sys.stderr.write(f'faults: {node} SIG{sig} ({mode}) ...\n')
        r = rig.with_options(cycles=60) if mode == 'lockstep' else rig
        # each fault its own folder: the signal waits for *this* run's clock (in one folder it found the first
        # run's 'starting the clock' and every later fault went unsent)
        sub = Path(run_root) / f'{i + 1:02d}_{node}_{sig}_{mode}'
        sub.mkdir(parents=True, exist_ok=True)
        rows.append(run_fault(r, node, sig, mode, sub))
    return rows


def format_table(rows: list[FaultResult]) -> str:
    lines = ['| fault | mode | bringup | ticks to 0 V | by | recording | messages kept |', '|---|---|---|---|---|---|---|']
    for r in rows:
        named = 'run completed' if r.ok else ('named: ' + '; '.join(p.split(' (see')[0] for p in r.problems[:2]))
        rec = 'complete' if r.recording_complete else ('repaired' if r.repaired else 'incomplete')
        ticks = '-' if r.ticks_to_safe is None else str(r.ticks_to_safe)
        lines.append(f'| {r.node} SIG{r.signal} | {r.mode} | {named} | {ticks} | {r.safe_by} | {rec} | '
                     f'{r.messages_kept} |')
    return '\n'.join(lines)

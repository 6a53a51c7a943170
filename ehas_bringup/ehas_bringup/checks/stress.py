"""Start-stop stress check of the realtime graph (issue 11: nodes that never die): ``./ehas bench --stress-starts N``.

Starts the realtime graph N times in a row (short runs, like ``./ehas run --mode realtime --duration D``)
and counts, per start: nodes that died (exit code other than 0: an exception, a signal, a stop that needed
SIGTERM/SIGKILL), fatal lines or tracebacks in the node logs, the run's problems, and processes of the run
left afterwards (environment with its ROS_DOMAIN_ID, or command line naming its folder). Target: none.
Run folders of clean starts are deleted; those of failed ones are kept and named in the result.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ['run_stress', 'processes_of_run']


def processes_of_run(domain: int, marker: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose environment carries ROS_DOMAIN_ID=``domain`` or whose
    command line holds ``marker``; zombies, this process and its ancestors (which may carry the variable
    themselves) left out (Linux /proc)."""
    out = []
    needle = f'ROS_DOMAIN_ID={domain}'.encode()
    mine = _ancestors()
    for e in os.listdir('/proc'):
        if not e.isdigit() or int(e) in mine:
            continue
        try:
            if Path(f'/proc/{e}/stat').read_text().rsplit(')', 1)[1].split()[0] == 'Z':
                continue
            cmd = Path(f'/proc/{e}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace').strip()
            env = Path(f'/proc/{e}/environ').read_bytes().split(b'\0')
        except (OSError, IndexError):
            continue
        if needle in env or (marker and marker in cmd):
            out.append((int(e), cmd))
    return out


def _ancestors() -> set[int]:
    """This process and its ancestors."""
    out, pid = set(), os.getpid()
    while pid > 1 and pid not in out:
        out.add(pid)
        try:
            pid = int(Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            break
    return out


def _log_faults(run_dir: Path) -> dict[str, list[str]]:
    """Node -> the lines of its log that tell of a death ('[fatal]', a traceback, 'Unable to convert')."""
    out: dict[str, list[str]] = {}
    for log in sorted((run_dir / 'logs').glob('*.log')):
        lines = [ln for ln in log.read_text(errors='replace').splitlines()
                 if '[fatal]' in ln or 'Traceback' in ln or 'Unable to convert' in ln]
        if lines:
            out[log.stem] = lines[:5]
    return out


def run_stress(starts: int = 30, *, rig_name: str = 'single_cylinder', duration: float = 2.0,
               runs_dir: Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Start the realtime graph ``starts`` times; per start the deaths, faults and leftovers. JSON-ready."""
    from ehas_plant.rig.description import load_rig

    from ..bringup import run_graph
    rig = load_rig(rig_name)
    root = Path(runs_dir) if runs_dir is not None else Path(tempfile.mkdtemp(prefix='ehas_stress_'))
    root.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    for k in range(starts):
        res = run_graph(rig, mode='realtime', run_root=root, duration=duration, progress=False)
        left = processes_of_run(res.domain_id, str(res.run_dir))
        end = time.monotonic() + 10.0
        while left and time.monotonic() < end:
            time.sleep(0.2)
            left = processes_of_run(res.domain_id, str(res.run_dir))
        died = {n: c for n, c in res.exit_codes.items() if c != 0}
        row = {'start': k + 1, 'ok': res.ok and not died and not left, 'died': died, 'problems': res.problems,
               'log_faults': _log_faults(res.run_dir), 'left_processes': [c for _p, c in left],
               'cpu_cores_total': sum(res.cpu_per_node.values()) if res.cpu_per_node else None,
               'run_dir': str(res.run_dir)}
        row['ok'] = row['ok'] and not row['log_faults']
        rows.append(row)
        if row['ok']:
            shutil.rmtree(res.run_dir, ignore_errors=True)
        if progress:
            sys.stderr.write(f"stress: start {k + 1}/{starts}: {'ok' if row['ok'] else 'FAILED'}"
                             + ('' if row['ok'] else f" died {died} problems {res.problems} "
                                f"faults {row['log_faults']} left {len(left)} ({res.run_dir})") + '\n')
    deaths = sum(len(r['died']) for r in rows)
    failed = [r for r in rows if not r['ok']]
    text = [f'stress: {starts} realtime starts of {rig_name} ({duration:g} s each, {time.monotonic() - t0:.0f} s '
            f'wall): {deaths} node deaths, {len(failed)} failed starts, '
            f'{sum(len(r["left_processes"]) for r in rows)} processes left behind'
            + (' (target: none)' if deaths or failed else '')]
    for r in failed:
        text.append(f"  start {r['start']}: died {r['died']}; problems {r['problems']}; faults {r['log_faults']}; "
                    f"left {r['left_processes']}; kept {r['run_dir']}")
    return {'starts': starts, 'rig': rig_name, 'duration_s': duration, 'node_deaths': deaths,
            'failed_starts': len(failed), 'runs': rows, 'text': '\n'.join(text)}

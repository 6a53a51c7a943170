"""Helpers of the tests that start ``./ehas run`` as a user would: the processes a run left, its run folder."""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from ehas_bringup.checks.stress import processes_of_run

ROOT = Path(__file__).resolve().parents[1]
_DOMAINS = [0]


def _domains_in_use() -> set[int]:
    used = set()
    for e in os.listdir('/proc'):
        if e.isdigit():
            try:
                env = Path(f'/proc/{e}/environ').read_bytes().split(b'\0')
            except OSError:
                continue
            for v in env:
                if v.startswith(b'ROS_DOMAIN_ID='):
                    try:
                        used.add(int(v.split(b'=', 1)[1]))
                    except ValueError:
                        pass
    return used


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID for one test run, in 215..229 (in the other range free of port clashes on Linux, away
    from the bringup's own 1..100 and the fault tests' 150..199), one no live process uses (another session
    of these tests, a colleague's run), starting from one that depends on this process."""
    _DOMAINS[0] += 1
    used = _domains_in_use()
    first = (os.getpid() + 5 * _DOMAINS[0]) % 15
    for k in range(15):
        d = 215 + (first + k) % 15
        if d not in used:
            return d
    return 215 + first


def wait_no_processes(domain: int, marker: str, timeout: float = 20.0) -> list[tuple[int, str]]:
    """Poll until no process of the run is left or ``timeout`` passes; returns what is left."""
    end = time.monotonic() + timeout
    left = processes_of_run(domain, marker)
    while left and time.monotonic() < end:
        time.sleep(0.2)
        left = processes_of_run(domain, marker)
    return left


def kill_all(procs: list[tuple[int, str]], marker: str) -> None:
    """SIGKILL what a failed test left (by pid), so that later tests start clean: only processes whose command
    line names ``marker`` (the test's own folder), never another session's that happens to share the domain."""
    for pid, cmd in procs:
        if marker not in cmd:
            continue
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass


def wait_for_clock(runs_dir: Path, proc: subprocess.Popen, timeout: float = 120.0) -> Path:
    """The run folder under ``runs_dir`` once its plant has started the clock (the graph is up); the plant's log
    is its own or, composed, the container's."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for log in [*runs_dir.glob('*/logs/plant.log'), *runs_dir.glob('*/logs/rig_container.log')]:
            if b'starting the clock' in log.read_bytes():
                return log.parent.parent
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f'./ehas run ended before the clock started ({proc.returncode}): {out} {err}')
        time.sleep(0.1)
    raise AssertionError(f'the clock did not start within {timeout} s')

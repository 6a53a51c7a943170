"""Helpers of the tests that start ``./ehas run`` as a user would: the processes a run left, its run folder."""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from ehas_bringup.stress import processes_of_run

ROOT = Path(__file__).resolve().parents[1]
_DOMAINS = [0]


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID for one test run: 215..229 (in the other range that is free of port clashes on Linux),
    away from the bringup's own 1..100 and the fault tests' 150..199."""
    _DOMAINS[0] += 1
    return 215 + (os.getpid() + 5 * _DOMAINS[0]) % 15


def wait_no_processes(domain: int, marker: str, timeout: float = 20.0) -> list[tuple[int, str]]:
    """Poll until no process of the run is left or ``timeout`` passes; returns what is left."""
    end = time.monotonic() + timeout
    left = processes_of_run(domain, marker)
    while left and time.monotonic() < end:
        time.sleep(0.2)
        left = processes_of_run(domain, marker)
    return left


def kill_all(procs: list[tuple[int, str]]) -> None:
    """SIGKILL what a failed test left (by pid), so that later tests start clean."""
    for pid, _cmd in procs:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass


def wait_for_clock(runs_dir: Path, proc: subprocess.Popen, timeout: float = 120.0) -> Path:
    """The run folder under ``runs_dir`` once its plant has started the clock (the graph is up)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for log in runs_dir.glob('*/logs/plant.log'):
            if b'starting the clock' in log.read_bytes():
                return log.parent.parent
        if proc.poll() is not None:
            raise AssertionError(f'./ehas run ended before the clock started ({proc.returncode}): '
                                 f'{proc.stderr.read() if proc.stderr else ""}')
        time.sleep(0.1)
    raise AssertionError(f'the clock did not start within {timeout} s')

"""However ``./ehas run`` ends, every node ends with it (issue 11), on both start paths.

A realtime ``./ehas run --duration 30`` is stopped by SIGINT, SIGTERM, SIGHUP or SIGKILL sent to the bringup
alone (the nodes run in their own sessions, so nothing else gets it), once with the nodes started directly
(no ``ros2`` on PATH) and once through ``ros2 run`` (the genuine ros2cli; skipped where it is not available).
Afterwards no process of the run may be left: none whose environment carries the run's ROS_DOMAIN_ID or
whose command line names its folder. A catchable signal must also stop the graph cleanly: every node exits
0, the bringup reports the signal, and the recording is closed (summary written).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest
from conftest import path_without_ros2
from ehas_bringup.recording.mcap_reader import is_complete
from run_processes import ROOT, fresh_domain, kill_all, processes_of_run, wait_for_clock, wait_no_processes

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGKILL]


def _path_env(request, path: str) -> str:
    if path == 'ros2':
        return f'{request.getfixturevalue("ros2cli_bin")}{os.pathsep}{os.environ["PATH"]}'
    return path_without_ros2(os.environ['PATH'])


@pytest.mark.parametrize('path', ['executable', 'ros2'])
@pytest.mark.parametrize('sig', SIGNALS, ids=[s.name for s in SIGNALS])
def test_no_node_outlives_the_bringup(request, tmp_path, path, sig):
    domain = fresh_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PATH=_path_env(request, path))
    proc = subprocess.Popen([str(ROOT / 'ehas'), 'run', '--mode', 'realtime', '--duration', '30', '--no-plots',
                             '--json', '--runs-dir', str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    left: list = []
    try:
        run_dir = wait_for_clock(tmp_path, proc)
        up = processes_of_run(domain, str(run_dir))
        wrappers = [c for _p, c in up if ' run ehas_' in c and 'ros2' in c]
        if path == 'ros2':
            assert len(wrappers) == 5, up      # every node under its ros2 run wrapper
        else:
            assert not wrappers, up
        assert sum('--params-file' in c for _p, c in up) >= 5, up
        time.sleep(2.0)   # some ticks to record
        os.kill(proc.pid, sig)
        out, err = proc.communicate(timeout=120)
        left = wait_no_processes(domain, str(run_dir))
        assert not left, f'left after {sig.name}: {left}'
        if sig == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
            return
        res = json.loads(out)
        assert proc.returncode == 1, err
        assert f'stopped by {sig.name}' in res['problems'], res['problems']
        assert res['exit_codes'] == {n: 0 for n in res['exit_codes']}, (res['exit_codes'], err)
        assert len(res['exit_codes']) == 5
        assert is_complete(run_dir / 'run.mcap')
        assert 'analysis' in res, res['problems']
        assert res['analysis']['ticks'] > 0, res['problems']   # (how many depends on the machine's load)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kill_all(left or processes_of_run(domain, str(tmp_path)), str(tmp_path))


@pytest.mark.parametrize('path', ['executable', 'ros2'])
def test_no_node_outlives_a_bringup_killed_during_start(request, tmp_path, path):
    """SIGKILL while the nodes are still starting (before the clock): under ``ros2 run`` a node may not yet
    have set its own parent-death signal when its wrapper dies; it then finds its bringup gone (EHAS_BRINGUP)."""
    domain = fresh_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PATH=_path_env(request, path))
    proc = subprocess.Popen([str(ROOT / 'ehas'), 'run', '--mode', 'realtime', '--duration', '30', '--no-plots',
                             '--runs-dir', str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=env, start_new_session=True)
    left: list = []
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:   # every node's own process exists (under ros2 run: the wrappers' children)
            up = processes_of_run(domain, str(tmp_path))
            if sum('--params-file' in c and ' run ehas_' not in c for _p, c in up) >= 5:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f'the nodes did not start: {processes_of_run(domain, str(tmp_path))}')
        assert not any(b'starting the clock' in p.read_bytes() for p in tmp_path.glob('*/logs/plant.log'))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        left = wait_no_processes(domain, str(tmp_path), timeout=60)
        assert not left, left
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kill_all(left or processes_of_run(domain, str(tmp_path)), str(tmp_path))


def _io_module(tmp_path, bringup_tag):
    from ehas_bringup.bringup import _write_params, effective_raw, find_executable
    from ehas_plant.rig.description import load_rig
    params = tmp_path / 'params.yaml'
    _write_params(params, effective_raw(load_rig('single_cylinder')), [])
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()), EHAS_BRINGUP=bringup_tag,
               PATH=path_without_ros2(os.environ['PATH']))
    return subprocess.Popen(find_executable('ehas_plant', 'io_module') + ['--ros-args', '--params-file', str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path,
                            start_new_session=True)


def test_a_node_whose_bringup_is_gone_stops_at_start(tmp_path):
    """EHAS_BRINGUP naming a process that has exited: the node ends by itself with exit 0; naming a live one
    (this test), it runs until stopped."""
    dead = subprocess.Popen(['true'])
    dead.wait()
    node = _io_module(tmp_path, f'{dead.pid}:1')
    try:
        out, _ = node.communicate(timeout=90)
    finally:
        if node.poll() is None:
            os.killpg(node.pid, signal.SIGKILL)
    assert node.returncode == 0, out
    start = open(f'/proc/{os.getpid()}/stat').read().rsplit(')', 1)[1].split()[19]
    live = _io_module(tmp_path, f'{os.getpid()}:{start}')
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            live.communicate(timeout=15)
        live.send_signal(signal.SIGINT)
        out, _ = live.communicate(timeout=60)
        assert live.returncode == 0, out
    finally:
        if live.poll() is None:
            os.killpg(live.pid, signal.SIGKILL)

"""Bad input to the graph: a malformed parameter stops a node naming it; a killed node fails the run
and the recording it leaves is complete."""
import os
import subprocess
import threading
import time

import pytest
from ehas_bringup.bringup import _write_params, effective_raw, find_executable, run_graph
from ehas_bringup.recording.mcap_reader import summary
from ehas_plant.rig.description import load_rig

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


def _start(package, exe, params, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    cmd = find_executable(package, exe) + ['--ros-args', '--params-file', str(params)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)


@pytest.mark.parametrize('path, value, words', [
    (('known', 'cylinder', 'bore'), None,
     "ROS parameter 'rig.known.cylinder.bore' (rig key 'known.cylinder.bore'): missing parameter 'known.cylinder.bore'"),
    (('rig', 'effects', 'spool_bandwidth'), -3.0,
     "ROS parameter 'rig.rig.effects.spool_bandwidth' (rig key 'rig.effects.spool_bandwidth')"),
    (('controller', 'type'), 'bangbang', "'bangbang'"),
])
def test_bad_parameter_stops_the_node_naming_it(tmp_path, path, value, words):
    """A missing, out-of-range or unknown rig parameter stops the node at start with its name."""
    raw = effective_raw(load_rig('single_cylinder'))
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    params = tmp_path / 'params.yaml'
    _write_params(params, raw, [])
    proc = _start('ehas_control', 'valve_controller', params, tmp_path)
    assert proc.returncode != 0
    assert words in proc.stderr + proc.stdout


def test_malformed_params_file_is_refused(tmp_path):
    """A params file that is not YAML stops the node with an error."""
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters: {rig: [unclosed\n')
    proc = _start('ehas_plant', 'io_module', params, tmp_path)
    assert proc.returncode != 0


def _signal_controller_after_start(tmp_path, signal_flag, delay):
    """A thread that sends ``signal_flag`` (pkill style) to the run's valve_controller ``delay`` s after
    the plant starts the clock."""
    def act():
        end = time.monotonic() + 120
        while time.monotonic() < end:
            for log in tmp_path.glob('*/logs/plant.log'):
                if b'starting the clock' in log.read_bytes():
                    time.sleep(delay)
                    subprocess.run(['pkill', signal_flag, '-f', f'valve_controller.*{log.parent.parent}'], check=False)
                    return
            time.sleep(0.1)

    t = threading.Thread(target=act)
    t.start()
    return t


def test_killed_controller_fails_the_run_and_the_recording_is_complete(tmp_path):
    """Killing the valve controller mid-run: the bringup reports it, and the MCAP is closed and indexed."""
    rig = load_rig('single_cylinder').with_options(cycles=60)

    t = _signal_controller_after_start(tmp_path, '-KILL', 1.0)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path, progress=False)
    t.join()
    assert not res.ok
    assert any('valve_controller' in p for p in res.problems), res.problems
    info = summary(res.mcap)
    assert info['complete']
    assert info['topics']['/ehas/sensors']['count'] > 100


def test_lockstep_stall_is_reported_not_hung(tmp_path):
    """A lockstep graph whose controller stops answering ends with a clear error within the stall timeout."""
    rig = load_rig('single_cylinder').with_options(cycles=60)

    t = _signal_controller_after_start(tmp_path, '-STOP', 0.5)
    started = time.monotonic()
    res = run_graph(rig, mode='lockstep', run_root=tmp_path, progress=False, stall_timeout=3.0)
    t.join()
    assert time.monotonic() - started < 60
    assert not res.ok
    log = (res.run_dir / 'logs' / 'plant.log').read_text()
    assert 'lockstep stalled' in log

"""The ``ros2`` path, with the genuine ROS 2 Jazzy command line (ros2cli 0.32.2 from ``../shared/vendor``,
installed by the session fixture ``ros2cli_bin``; skipped where it is not available).

* ``./ehas run`` through ``ros2 run``: a lockstep run equal to ``ehas sim`` sample for sample, and CPU per node
  measured on the node processes (not the wrappers);
* on a running realtime rig started through ``ros2 run``: ``ros2 node list``, ``ros2 topic list/echo/hz`` and
  ``ros2 param get``, with ``ehas topics`` giving the same answers; stopped by SIGINT, every node exits 0;
* ``source ros_ws/install/setup.bash`` in a clean shell (``env -i``) gives a working ROS environment.

Stopping by each signal through ``ros2 run`` is in tests/test_bringup_signals.py (same fixture).
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
import yaml
from run_processes import ROOT, fresh_domain, kill_all, processes_of_run, wait_for_clock, wait_no_processes

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

NODES = ['/io_module', '/motion_planner', '/plant', '/recorder', '/valve_controller']


def _ros2_env(bin_dir, domain):
    return dict(os.environ, PATH=f'{bin_dir}{os.pathsep}{os.environ["PATH"]}', ROS_DOMAIN_ID=str(domain))


def test_lockstep_run_through_ros2_run_equals_the_simulator(ros2cli_bin, tmp_path, monkeypatch):
    """1 cycle at 1 Hz started with ``ros2 run``: every recorded measurement, command and coil voltage equals
    ``ehas sim``; CPU is measured on each node's own process (a ros2 run wrapper only waits: ~0 cores)."""
    from ehas_bringup.bringup import find_executable, run_graph
    from ehas_bringup.offline.simulator import simulate
    from ehas_plant.rig.description import load_rig
    from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_MEASUREMENTS, command_topic
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    domain = fresh_domain()
    monkeypatch.setenv('PATH', f'{ros2cli_bin}{os.pathsep}{os.environ["PATH"]}')
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    assert find_executable('ehas_plant', 'plant')[:2] == ['ros2', 'run']
    rig = load_rig('single_cylinder').with_options(cycles=1)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path, progress=False)
    assert res.ok, res.problems
    assert set(res.exit_codes) == {n.lstrip('/') for n in NODES} and set(res.exit_codes.values()) == {0}
    assert set(res.node_pids) == set(res.exit_codes)
    assert all(c > 0.02 for c in res.cpu_per_node.values()), res.cpu_per_node
    sim = simulate(rig)
    n = len(sim)
    got = {}
    with AnyReader([res.mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            if conn.topic in (TOPIC_MEASUREMENTS, TOPIC_COIL, command_topic('cylinder')):
                got.setdefault(conn.topic, []).append(list(reader.deserialize(raw, conn.msgtype).position))
    for topic, cols in ((TOPIC_MEASUREMENTS, ('y', 'p_pump', 'q_pump')), (TOPIC_COIL, ('coil',)),
                        (command_topic('cylinder'), ('voltage',))):
        values = np.array(got[topic])
        assert values.shape[0] == n, topic
        for j, c in enumerate(cols):
            np.testing.assert_allclose(values[:, j], sim[c], rtol=0, atol=1e-12, err_msg=f'{topic} {c}')
    assert not wait_no_processes(domain, str(res.run_dir))


@pytest.fixture(scope='module')
def rig(ros2cli_bin, tmp_path_factory):
    """A realtime rig started by ``./ehas run`` through ``ros2 run``, running for the module's tests."""
    runs = tmp_path_factory.mktemp('ros2_rig')
    domain = fresh_domain()
    env = _ros2_env(ros2cli_bin, domain)
    proc = subprocess.Popen([str(ROOT / 'ehas'), 'run', '--mode', 'realtime', '--duration', '600', '--no-plots',
                             '--json', '--runs-dir', str(runs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    state = {'env': env, 'domain': domain, 'proc': proc, 'runs': runs}
    try:
        state['run_dir'] = wait_for_clock(runs, proc)
        yield state
    finally:
        _stop_rig(proc, env, domain, runs)


def _stop_rig(proc, env, domain, runs) -> None:
    """A rig's bringup killed if it still runs, the ros2 daemon stopped, the run's nodes gone."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    subprocess.run(['ros2', 'daemon', 'stop'], env=env, capture_output=True, timeout=60)
    kill_all(processes_of_run(domain, str(runs)), str(runs))


def _run(rig, *cmd, timeout=240):   # generous: a CLI start took 20-60 s at load average 14-29
    proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, env=rig['env'])
    assert proc.returncode == 0, (cmd, proc.stdout, proc.stderr)
    return proc.stdout


def _discovered(rig, cmd, complete, tries=5):
    """Run a graph query until its answer is ``complete`` (discovery is eventually consistent: on a loaded
    machine a few seconds of spin time may not see every participant yet); returns the last answer."""
    for _ in range(tries):
        out = _run(rig, *cmd)
        if complete(out):
            break
    return out


def test_every_node_runs_under_ros2_run(rig):
    up = processes_of_run(rig['domain'], str(rig['run_dir']))
    assert sum(' run ehas_' in c and '/ros2' in c for _p, c in up) == 5, up


def test_ros2_node_list(rig):
    out = _discovered(rig, ['ros2', 'node', 'list', '--no-daemon', '--spin-time', '3'],
                      lambda o: len(o.split()) >= len(NODES))
    assert out.split() == NODES


def test_ros2_topic_list_equals_ehas_topics_list(rig):
    from ehas_bringup.bringup import rig_topics
    from ehas_plant.rig.description import load_rig
    want = set(rig_topics(load_rig('single_cylinder'))) - {'/clock'} | {'/ehas/rig_description'}

    def complete(out):
        return want <= {ln.split()[0] for ln in out.splitlines()}
    ros2 = _discovered(rig, ['ros2', 'topic', 'list', '-t', '--no-daemon', '--spin-time', '3'], complete)
    ours = _discovered(rig, [str(ROOT / 'ehas'), 'topics', 'list', '-t', '--spin-time', '3'], complete)
    assert ours == ros2
    assert '/ehas/sensors [sensor_msgs/msg/JointState]' in ours.splitlines()


def test_ros2_topic_echo_equals_ehas_topics_echo(rig):
    """The latched rig description, byte for byte; a 1 kHz JointState, field by field (values differ)."""
    args = ['echo', '/ehas/rig_description', '--once']
    ros2 = _run(rig, 'ros2', 'topic', *args, '--no-daemon', '--spin-time', '3')
    ours = _run(rig, str(ROOT / 'ehas'), 'topics', *args)
    assert ours == ros2
    assert ros2.startswith('data: "') and ros2.endswith('..."\n---\n')
    args = ['echo', '/ehas/measurements', '--once', '--no-lost-messages']
    ros2 = yaml.safe_load(_run(rig, 'ros2', 'topic', *args, '--no-daemon', '--spin-time', '3').split('---')[0])
    ours = yaml.safe_load(_run(rig, str(ROOT / 'ehas'), 'topics', *args).split('---')[0])
    assert list(ours) == list(ros2) == ['header', 'name', 'position', 'velocity', 'effort']
    assert ours['name'] == ros2['name'] == ['cylinder/position', 'pump/pressure', 'pump/flow']
    assert len(ours['position']) == len(ros2['position']) == 3


def test_message_printer_equals_rosidl_runtime_py(ros2cli_bin):
    """Our YAML printer against rosidl_runtime_py's message_to_yaml (what ros2 topic echo uses), run in the
    ros2cli environment on messages with nested fields, arrays, bytes and long strings."""
    code = '''
from rosidl_runtime_py import message_to_yaml as theirs
from ehas_bringup.topics_cli import message_to_yaml as ours
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import String
d = DiagnosticArray(status=[DiagnosticStatus(level=b'\\x02', name='n: x', message='m' * 200,
                                            values=[KeyValue(key='k', value='v')])])
msgs = [JointState(name=['a'] * 200, position=[0.1 * k for k in range(200)]), d, String(data='x\\ny' * 100)]
for m in msgs:
    for kw in ({}, {'truncate_length': 128}, {'no_arr': True}, {'no_str': True}, {'flow_style': True}):
        assert ours(m, **kw) == theirs(m, **kw), (type(m).__name__, kw, ours(m, **kw), theirs(m, **kw))
print('SAME')
'''
    proc = subprocess.run([str(ros2cli_bin / 'python'), '-c', code], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == 'SAME', proc.stdout + proc.stderr


def test_ros2_topic_hz(rig):
    hz = subprocess.Popen(['ros2', 'topic', 'hz', '/ehas/sensors', '--window', '500', '--spin-time', '3'],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=rig['env'],
                          start_new_session=True)
    try:
        end = time.monotonic() + 60
        lines = []
        while time.monotonic() < end and sum('average rate' in ln for ln in lines) < 2:
            line = hz.stdout.readline()
            if not line:
                break
            lines.append(line)
    finally:
        os.killpg(hz.pid, signal.SIGINT)
        hz.communicate(timeout=30)
    rates = [float(m) for m in re.findall(r'average rate: ([\d.]+)', ''.join(lines))]
    assert len(rates) >= 2 and all(r > 0 for r in rates), lines


def _answer(out: str) -> list[str]:
    """The tool's answer lines: without Fast DDS's own log lines (e.g. a shared-memory port of a killed process:
    '[RTPS_TRANSPORT_SHM Error] Failed init_port ...', printed on stdout by the middleware, not by ros2cli)."""
    return [ln for ln in out.strip().splitlines() if 'RTPS_' not in ln]


def test_ros2_param_get(rig):
    out = _run(rig, 'ros2', 'param', 'get', '/plant', 'mode', '--no-daemon', '--spin-time', '3')
    assert _answer(out) == ['String value is: realtime'], out
    out = _run(rig, 'ros2', 'param', 'get', '/valve_controller', 'actuator', '--no-daemon', '--spin-time', '3')
    assert _answer(out) == ['String value is: cylinder'], out


def test_realtime_rig_through_ros2_run_stops_cleanly_with_cpu_per_node(rig):
    """SIGINT to the bringup: every node (under its wrapper) exits 0, the recording is analysed, and the CPU per
    node is the node's own (each of these 1 kHz loops takes well above 0.02 cores; a wrapper ~0)."""
    proc = rig['proc']
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    res = json.loads(out)
    assert res['problems'] == ['stopped by SIGINT'], (res['problems'], err)
    assert res['exit_codes'] == {n.lstrip('/'): 0 for n in NODES}
    assert res['analysis']['ticks'] > 0
    assert set(res['cpu_cores_per_node']) == set(res['exit_codes'])
    assert all(c > 0.02 for c in res['cpu_cores_per_node'].values()), res['cpu_cores_per_node']
    subprocess.run(['ros2', 'daemon', 'stop'], env=rig['env'], capture_output=True, timeout=60)
    assert not wait_no_processes(rig['domain'], str(rig['run_dir']))


def test_setup_bash_in_a_clean_shell_gives_a_ros_environment(ros2cli_bin):
    """``env -i bash -c 'source ros_ws/install/setup.bash'``: ROS_DISTRO, the venv chained as an ament prefix,
    its bin on PATH, our packages importable, and with ros2 (here from the test's environment, put on PATH
    the way a ros2 installed into .venv would be) ``ros2 interface show`` and ``ros2 pkg executables`` work."""
    import sys
    venv = sys.prefix
    script = (f'source {ROOT}/ros_ws/install/setup.bash && export PATH={ros2cli_bin}:$PATH && '
              'echo "DISTRO=$ROS_DISTRO" && echo "AMENT=$AMENT_PREFIX_PATH" && echo "PATH=$PATH" && '
              'python3 -c "import ehas_bringup.bringup, ehas_plant.rig.description, rclpy; print(\'IMPORTS OK\')" && '
              'ros2 interface show sensor_msgs/msg/JointState && ros2 pkg executables ehas_plant')
    proc = subprocess.run(['env', '-i', f'HOME={os.environ.get("HOME", "/root")}', 'PATH=/usr/bin:/bin',
                           'ROS_DOMAIN_ID=229', 'bash', '--noprofile', '--norc', '-c', script],
                          capture_output=True, text=True, timeout=120, cwd='/')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert 'DISTRO=jazzy' in lines
    ament = next(ln for ln in lines if ln.startswith('AMENT=')).split('=', 1)[1].split(':')
    assert venv in ament and all(p for p in ament)
    assert f'{ROOT}/ros_ws/install/ehas_plant' in ament
    path = next(ln for ln in lines if ln.startswith('PATH=')).split('=', 1)[1].split(':')
    assert f'{venv}/bin' in path
    assert 'IMPORTS OK' in lines
    assert 'float64[] position' in proc.stdout
    assert 'ehas_plant plant' in lines and 'ehas_plant io_module' in lines


def test_the_tools_see_a_composed_all_rig_whose_messages_stay_in_process(ros2cli_bin, tmp_path):
    """composed-all hands its messages over in process (spin.InProcessRoute) while no reader outside has
    matched: ``ros2 topic echo`` joining then gets the topic through DDS, ``ros2 param get`` is answered (the
    services run in the timed loop's slack), and the recording still has one message per tick."""
    from rosbags.highlevel import AnyReader
    domain = fresh_domain()
    env = _ros2_env(ros2cli_bin, domain)
    proc = subprocess.Popen([str(ROOT / 'ehas'), 'run', '--mode', 'realtime', '--duration', '600', '--no-plots',
                             '--json', '--arrangement', 'composed-all', '--runs-dir', str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    state = {'env': env}
    try:
        run_dir = wait_for_clock(tmp_path, proc)
        args = ['echo', '/ehas/measurements', '--once', '--no-lost-messages', '--no-daemon', '--spin-time', '3']
        msg = yaml.safe_load(_run(state, 'ros2', 'topic', *args).split('---')[0])
        assert msg['name'] == ['cylinder/position', 'pump/pressure', 'pump/flow'] and len(msg['position']) == 3
        out = _run(state, 'ros2', 'param', 'get', '/io_module', 'mode', '--no-daemon', '--spin-time', '3')
        assert _answer(out) == ['String value is: realtime'], out
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        res = json.loads(out)
        assert res['problems'] == ['stopped by SIGINT'], (res['problems'], err)
        assert res['exit_codes'] == {'rig_container': 0}
    finally:
        _stop_rig(proc, env, domain, tmp_path)
    counts = {}
    with AnyReader([run_dir / 'run.mcap']) as reader:
        for conn in reader.connections:
            counts[conn.topic] = conn.msgcount
    ticks = counts['/ehas/sensors']
    assert ticks > 500
    for topic in ('/ehas/measurements', '/ehas/cylinder/command', '/ehas/plant/state'):
        assert abs(counts[topic] - ticks) <= 2, counts      # the last tick's answers may follow the stop
    assert counts['/ehas/coil'] >= ticks - 2, counts       # the cRIO loop's coil also runs before the clock

"""``./ehas topics list|echo|hz`` (ehas_bringup.topics_cli): ros2 topic's answers without ros2cli.

The printer and the rate statistics are checked on known inputs; the verbs against a running realtime rig
started by ``./ehas run`` (its own ROS_DOMAIN_ID). The comparison with the genuine ``ros2 topic`` is in
tests/test_ros2cli.py.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess

import pytest
import yaml
from run_processes import ROOT, fresh_domain, kill_all, processes_of_run, wait_for_clock, wait_no_processes

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

CHANNELS = ['cylinder/position', 'pump/pressure', 'pump/flow']


def test_message_to_yaml_prints_like_ros2_topic_echo():
    """Block style, fields in declaration order, nested messages, empty arrays as [], strings quoted only
    where YAML needs it; truncation after N elements with '...'."""
    from ehas_bringup.topics_cli import message_to_yaml
    from sensor_msgs.msg import JointState
    msg = JointState(name=['a/x', 'b/y'], position=[1.5, -2.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 3, 4, 'base'
    assert message_to_yaml(msg) == ('header:\n  stamp:\n    sec: 3\n    nanosec: 4\n  frame_id: base\n'
                                    'name:\n- a/x\n- b/y\nposition:\n- 1.5\n- -2.0\nvelocity: []\neffort: []\n')
    assert message_to_yaml(msg, truncate_length=1).split('position:\n')[1].startswith("- 1.5\n- '...'\n")
    assert "name: '<sequence type: string, length: 2>'" in message_to_yaml(msg, no_arr=True)
    assert "frame_id: '<string length: <4>>'" in message_to_yaml(msg, no_str=True)
    from std_msgs.msg import String
    assert message_to_yaml(String(data='x' * 130), truncate_length=128) == f"data: {'x' * 128}...\n"


def test_rate_window_statistics():
    """Rate = 1 / mean interval, min, max, population std dev over the last N intervals; a report once per
    second of messages."""
    from ehas_bringup.topics_cli import RateWindow, format_rate
    rw = RateWindow(window=3)
    t = 0
    for dt in (1_000_000, 3_000_000, 1_000_000, 2_000_000):   # ns; the first interval drops out of the window
        t += dt
        rw.add(t)
    rate, lo, hi, std, n = rw.stats()
    assert n == 3 and lo == pytest.approx(1e-3) and hi == pytest.approx(3e-3)
    assert rate == pytest.approx(500.0)
    assert std == pytest.approx((2 / 3) ** 0.5 * 1e-3)
    assert format_rate(rw.stats()) == 'average rate: 500.000\n\tmin: 0.001s max: 0.003s std dev: 0.00082s window: 3'
    rw = RateWindow(window=10)
    due = []
    for k in range(2500):
        rw.add(k * 1_000_000)
        due.append(rw.due())
    assert sum(due) == 2                       # at 1.0 s and 2.0 s after the first interval


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    """A realtime rig running for the module's tests; stopped (SIGINT) and checked for leftovers after."""
    runs = tmp_path_factory.mktemp('topics_rig')
    domain = fresh_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([str(ROOT / 'ehas'), 'run', '--mode', 'realtime', '--duration', '600', '--no-plots',
                             '--json', '--runs-dir', str(runs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    try:
        run_dir = wait_for_clock(runs, proc)
        yield {'env': env, 'domain': domain, 'run_dir': run_dir}
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        assert out.startswith('{'), err
        res = json.loads(out)
        assert 'stopped by SIGINT' in res['problems']
        assert res['exit_codes'] == {n: 0 for n in res['exit_codes']}
        assert not wait_no_processes(domain, str(run_dir))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kill_all(processes_of_run(domain, str(runs)), str(runs))


def _topics(rig, *args, timeout=240):   # generous: a CLI start took 20-60 s at load average 14-29
    proc = subprocess.run([str(ROOT / 'ehas'), 'topics', *args], capture_output=True, text=True, timeout=timeout,
                          env=rig['env'])
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_list_names_every_topic_of_the_rig_with_its_type(rig):
    out = _topics(rig, 'list', '-t')
    got = dict(line.split(' ', 1) for line in out.splitlines())
    js = '[sensor_msgs/msg/JointState]'
    want = {'/diagnostics': '[diagnostic_msgs/msg/DiagnosticArray]',
            '/ehas/coil': js, '/ehas/cylinder/command': js, '/ehas/demand': js, '/ehas/measurements': js,
            '/ehas/plant/state': js, '/ehas/sensors': js, '/ehas/rig_description': '[std_msgs/msg/String]',
            '/ehas/ready': '[std_msgs/msg/String]',
            '/parameter_events': '[rcl_interfaces/msg/ParameterEvent]', '/rosout': '[rcl_interfaces/msg/Log]'}
    assert got == want
    assert list(got) == sorted(got)
    assert _topics(rig, 'list').split() == sorted(want)
    assert _topics(rig, 'list', '-c').strip() == str(len(want))


def test_echo_once_gets_the_latched_rig_description(rig):
    """The recorder's transient-local /ehas/rig_description reaches a late subscriber: the run's rig."""
    from ehas_bringup.bringup import effective_raw
    from ehas_plant.rig.description import load_rig
    out = _topics(rig, 'echo', '/ehas/rig_description', '--once', '--full-length')
    doc, rest = out.split('---\n', 1)
    assert rest == ''
    assert yaml.safe_load(yaml.safe_load(doc)['data']) == effective_raw(load_rig('single_cylinder'))
    short = _topics(rig, 'echo', '/ehas/rig_description', '--once')
    assert yaml.safe_load(short.split('---\n')[0])['data'].endswith('...')
    assert len(yaml.safe_load(short.split('---\n')[0])['data']) == 128 + 3


def test_echo_count_prints_measurements_in_order(rig):
    out = _topics(rig, 'echo', '/ehas/measurements', '--count', '5', '--no-lost-messages')
    docs = [yaml.safe_load(d) for d in out.split('---\n') if d.strip()]
    assert len(docs) == 5
    stamps = [d['header']['stamp']['sec'] * 10**9 + d['header']['stamp']['nanosec'] for d in docs]
    assert stamps == sorted(stamps) and len(set(stamps)) == 5
    for d in docs:
        assert d['name'] == CHANNELS and len(d['position']) == 3
    field = _topics(rig, 'echo', '/ehas/measurements', '--once', '--field', 'name', '--no-lost-messages')
    assert field == "['cylinder/position', 'pump/pressure', 'pump/flow']\n---\n"


def test_echo_of_an_absent_topic_says_so(rig):
    proc = subprocess.run([str(ROOT / 'ehas'), 'topics', 'echo', '/no/such/topic', '--once', '--spin-time', '1'],
                          capture_output=True, text=True, timeout=240, env=rig['env'])
    assert proc.returncode == 1
    assert 'topic [/no/such/topic] does not appear to be published yet' in proc.stderr


def test_hz_reports_rate_and_interval_statistics(rig):
    out = _topics(rig, 'hz', '/ehas/sensors', '--duration', '4.5', '--window', '500')
    reports = re.findall(r'average rate: ([\d.]+)\n\tmin: ([\d.]+)s max: ([\d.]+)s std dev: ([\d.]+)s window: (\d+)\n',
                         out)
    assert len(reports) >= 2 and out.count('average rate') == len(reports), out
    for rate, lo, hi, std, n in reports:
        assert 0 < int(n) <= 500
        assert float(lo) - 0.0005 <= 1 / float(rate) <= float(hi) + 0.0005   # mean between min and max
        assert float(std) >= 0

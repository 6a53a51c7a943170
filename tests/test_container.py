"""Several nodes in one process (issue 9, the composed arrangement): :func:`ehas_plant.runtime.process.run_nodes`
and its :class:`~ehas_plant.runtime.spin.Host` keep :func:`run_node`'s behaviour for every hosted node.

Each case runs two small nodes in one process: ``probe_a`` has a 1 kHz loop (yielding ``TICK``) that
publishes a JointState, ``probe_b`` takes it in a callback; both have a ``safe_state``. A fatal error in
either (in a loop or in a callback) puts *both* in their safe state, the failing one first, and exits
non-zero (1, or 2 for a RigError); a stop signal ends both with 0; both names are on the graph; a message
between them is delivered in the same period (in process), through DDS or, with ``in_process``, without it.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from run_processes import fresh_domain

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

NODES = textwrap.dedent('''
    import sys
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from ehas_plant.errors import RigError
    from rclpy.serialization import serialize_message
    from ehas_plant.runtime.node_common import REALTIME_QOS, channels_msg
    from ehas_plant.runtime.process import run_nodes
    from ehas_plant.runtime.spin import TICK
    from ehas_plant.runtime.stop import running

    class A(Node):
        def __init__(self):
            super().__init__('probe_a')
            self.tick = 1e-3
            self.pub = self.create_publisher(JointState, '/probe/x', REALTIME_QOS)
        def loop(self):
            k = 0
            print('UP', flush=True)
            while running():
                msg = channels_msg(['a/x'], [float(k)], k)
                self.pub.publish(serialize_message(msg) if IN_PROCESS else msg)
                k += 1
                if k == 100:
                    route = self.spinner._routes.get('/probe/x')
                    print('ROUTE', route is not None and route.local, flush=True)
                if MODE == 'fail_loop' and k == 200:
                    raise RuntimeError('injected fault in a loop')
                yield TICK
            print('A ENDED', k, flush=True)
        def safe_state(self, reason):
            print('SAFE probe_a:', reason, flush=True)

    class B(Node):
        def __init__(self):
            super().__init__('probe_b')
            self.taken = 0
            self.same_period = 0
            self.create_subscription(JointState, '/probe/x', self.on_msg, REALTIME_QOS, raw=IN_PROCESS)
        def on_msg(self, msg):
            self.taken += 1
            if MODE == 'fail_callback' and self.taken == 200:
                raise RigError('injected fault in a callback')
        def close(self):
            print('TAKEN', self.taken, flush=True)
        def safe_state(self, reason):
            print('SAFE probe_b:', reason, flush=True)
''')


def _start(mode: str, domain: int, in_process: bool = False) -> subprocess.Popen:
    """``in_process``: A publishes serialized bytes, B reads them raw, and the container hands them over
    without DDS (spin.InProcessRoute)."""
    code = (f'MODE = {mode!r}\nIN_PROCESS = {in_process!r}\n' + NODES
            + f'\nraise SystemExit(run_nodes([A, B], [], in_process={in_process!r}))\n')
    env = dict(os.environ, PYTHONUNBUFFERED='1', ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


def _wait_up(proc: subprocess.Popen, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.strip() == 'UP':
            return
        if proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f'the container did not come up: {proc.stderr.read()}')


@pytest.mark.parametrize('in_process', [False, True])
@pytest.mark.parametrize('mode, code, culprit', [('fail_loop', 1, 'probe_a'), ('fail_callback', 2, 'probe_b')])
def test_a_fatal_error_in_one_hosted_node_puts_every_node_safe(mode, code, culprit, in_process):
    proc = _start(mode, fresh_domain(), in_process)
    _wait_up(proc)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    safe = [line for line in out.splitlines() if line.startswith('SAFE ')]
    assert len(safe) == 2, out
    assert safe[0].startswith(f'SAFE {culprit}:'), out            # the failing node first
    assert 'injected fault' in safe[0] and 'in the same container' in safe[1], out
    assert f'[fatal] {culprit}: ' in err, err


@pytest.mark.parametrize('in_process', [False, True])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_ends_every_hosted_node_with_exit_0(sig, in_process):
    proc = _start('run', fresh_domain(), in_process)
    _wait_up(proc)
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert 'A ENDED' in out and 'SAFE' not in out, out
    assert f'ROUTE {in_process}' in out, out                      # handed over in process, or through DDS
    taken = int(out.split('TAKEN')[1].split()[0])
    sent = int(out.split('A ENDED')[1].split()[0])
    # in process, every message published by one hosted node reached the other (reliable, delivered in-period)
    assert taken == sent, out


def test_every_hosted_node_is_on_the_graph_under_its_own_name():
    domain = fresh_domain()
    proc = _start('run', domain)
    try:
        _wait_up(proc)
        probe = textwrap.dedent('''
            import time, rclpy
            rclpy.init()
            n = rclpy.create_node('graph_probe')
            end = time.monotonic() + 20
            names = set()
            while time.monotonic() < end and not {'probe_a', 'probe_b'} <= names:
                rclpy.spin_once(n, timeout_sec=0.2)
                names = {name for name, _ns in n.get_node_names_and_namespaces()}
            print(sorted(names))
        ''')
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        names = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, timeout=60,
                               env=env).stdout
        assert "'probe_a'" in names and "'probe_b'" in names, names
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0


def test_rig_container_refuses_an_unknown_node_and_a_name_given_twice():
    from ehas_bringup.rig_container import parse_nodes
    assert parse_nodes(['plant', 'valve_controller:valve_controller_v1']) == [
        ('plant', None), ('valve_controller', 'valve_controller_v1')]
    assert parse_nodes(['plant', 'recorder']) == [('plant', None), ('recorder', None)]   # composed-all
    with pytest.raises(ValueError, match="unknown node 'bag_player'"):
        parse_nodes(['bag_player'])
    with pytest.raises(ValueError, match='given twice'):
        parse_nodes(['valve_controller', 'valve_controller'])

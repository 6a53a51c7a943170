"""How a node process ends (issue 11): signals stop the loop and exit 0, a fatal error puts the
outputs in their safe state before exiting non-zero, and a stop never lands inside rclpy's message
conversion (the io_module's ``take_message`` RuntimeError).

Each case runs a small node in its own process through :func:`ehas_plant.runtime.process.run_node`,
the same ``main`` every rig node uses.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A node that publishes and takes a JointState at 1 kHz on one topic (the io_module's path:
# FastSpin.take_message on a busy subscription), and says when it is up.
NODE = textwrap.dedent('''
    import sys, time
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime.node_common import REALTIME_QOS, channels_msg
    from ehas_plant.runtime.process import run_node
    from ehas_plant.runtime.spin import FastSpin
    from ehas_plant.runtime.stop import running

    class Busy(Node):
        def __init__(self):
            super().__init__('lifecycle_probe')
            self.pub = self.create_publisher(JointState, '/lifecycle/loop', REALTIME_QOS)
            self.create_subscription(JointState, '/lifecycle/loop', self.on_msg, REALTIME_QOS)
            self.taken = 0
        def on_msg(self, msg):
            self.taken += 1
        def safe_state(self, reason):
            print('SAFE STATE:', reason, flush=True)

    def spin(node):
        spinner = FastSpin(node)
        k = 0
        print('UP', flush=True)
        while running():
            node.pub.publish(channels_msg(['a/x'] * 32, [float(k)] * 32, k))
            spinner.spin_once(0.0)
            k += 1
            if MODE == 'fail' and k == 200:
                raise RuntimeError('injected fault')
            time.sleep(0.001)
        print('TAKEN', node.taken, flush=True)
''')


def _start(mode: str) -> subprocess.Popen:
    code = f'MODE = {mode!r}\n' + NODE + '\nraise SystemExit(run_node(Busy, [], spin=spin))\n'
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


def _wait_up(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.strip() == 'UP':
            return
        if proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f'probe node did not come up: {proc.stderr.read()}')


def _communicate_or_stacks(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """``proc.communicate(timeout)``; a process still alive then fails the test with its threads' native
    stacks (gdb, where installed), so that a rare hang says where it hangs."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stacks = 'gdb not installed'
        if shutil.which('gdb'):
            stacks = subprocess.run(['gdb', '-p', str(proc.pid), '-batch', '-ex', 'thread apply all bt 25'],
                                    capture_output=True, text=True, timeout=60).stdout[-12000:]
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f'the node did not exit within {timeout:g} s of its stop signal\nstderr:\n{err[-3000:]}\n'
                    f'stacks:\n{stacks}')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_stop_signal_ends_the_loop_with_exit_0(sig):
    proc = _start('run')
    _wait_up(proc)
    time.sleep(0.3)
    proc.send_signal(sig)
    out, err = _communicate_or_stacks(proc, 20)
    assert proc.returncode == 0, err
    assert 'TAKEN' in out and int(out.split('TAKEN')[1].split()[0]) > 0
    assert 'Traceback' not in err


def test_signal_storm_never_kills_a_node_inside_take_message():
    """SIGINT at many random moments of a busy 1 kHz take loop: every process exits 0.

    Before the stop flag, the handler raised KeyboardInterrupt inside the message conversion of
    ``take_message`` and the node died with 'Unable to convert call argument' (issue 11)."""
    import random
    rng = random.Random(11)
    procs = [_start('run') for _ in range(8)]
    for p in procs:
        _wait_up(p)
    for p in procs:
        time.sleep(rng.uniform(0.0, 0.05))
        p.send_signal(signal.SIGINT)
    for p in procs:
        out, err = _communicate_or_stacks(p, 20)
        assert p.returncode == 0, err
        assert 'Unable to convert' not in err


def test_fatal_error_puts_outputs_safe_then_exits_1():
    proc = _start('fail')
    _wait_up(proc)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 1
    assert 'SAFE STATE: unhandled RuntimeError: injected fault' in out
    assert '[fatal] unhandled RuntimeError: injected fault' in err


def test_node_ends_when_its_parent_dies():
    """PR_SET_PDEATHSIG: a node whose parent (the bringup, or the ``ros2 run`` wrapper) is SIGKILLed ends too."""
    code = f'MODE = "run"\n' + NODE + '\nraise SystemExit(run_node(Busy, [], spin=spin))\n'
    parent = subprocess.Popen(
        [sys.executable, '-c', textwrap.dedent(f'''
            import subprocess, sys, time
            child = subprocess.Popen([sys.executable, '-c', {code!r}], stdout=subprocess.PIPE, text=True)
            assert child.stdout.readline().strip() == 'UP'
            print(child.pid, flush=True)
            time.sleep(60)
        ''')], stdout=subprocess.PIPE, text=True, start_new_session=True)
    child_pid = int(parent.stdout.readline())
    parent.kill()
    parent.wait(timeout=10)
    end = time.monotonic() + 15
    while time.monotonic() < end:
        try:
            os.kill(child_pid, 0)
        except ProcessLookupError:
            return
        try:   # a zombie re-parented to init counts as gone once reaped; check its state
            with open(f'/proc/{child_pid}/stat') as f:
                if f.read().split()[2] == 'Z':
                    return
        except FileNotFoundError:
            return
        time.sleep(0.1)
    os.kill(child_pid, signal.SIGKILL)
    pytest.fail('the node outlived its parent')


_HUNG = (-14, 242)   # ehas_plant.runtime.exit_codes.TEARDOWN_HUNG_CODES: SIGALRM, alone and through ros2 run


@pytest.mark.parametrize('hang, spin, codes, said', [
    ('time.sleep(60)', 'clean', (0,), 'the middleware teardown did not finish within'),   # the GIL released
    ('ctypes.PyDLL(None).sleep(60)', 'clean', _HUNG, 'Timeout'),     # the GIL held after a clean run: SIGALRM
    ('ctypes.PyDLL(None).sleep(60)', 'fail', (1,), 'Timeout'),       # the GIL held after an error: exit 1
])
def test_a_hung_teardown_ends_the_process_within_the_bringups_grace(hang, spin, codes, said):
    """A teardown that never returns: the guard's timer ends the process with the node's exit code; where the
    hang holds the interpreter's lock, every thread's stack is said and, after a clean run, the kernel's SIGALRM
    ends it (the bringup's 'teardown hung' warning: the node's work was done), after an error faulthandler
    (exit 1)."""
    from ehas_plant.runtime.exit_codes import TEARDOWN_HUNG_CODES
    assert _HUNG == TEARDOWN_HUNG_CODES
    code_text = textwrap.dedent(f'''
        import ctypes, time
        from rclpy.node import Node
        from ehas_plant.errors import RigError
        from ehas_plant.runtime.process import run_node
        class Hang(Node):
            def __init__(self):
                super().__init__('teardown_probe')
                print('UP', flush=True)
            def destroy_node(self):
                {hang}
        def clean(node):
            pass
        def fail(node):
            raise RigError('probe: a rig error before the teardown')
        raise SystemExit(run_node(Hang, [], spin={spin}))
    ''')
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-c', code_text], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    out, err = _communicate_or_stacks(proc, 30)
    assert proc.returncode in codes, (proc.returncode, err)
    assert said in err
    assert time.monotonic() - t0 < 25


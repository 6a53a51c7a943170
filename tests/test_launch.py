"""A rig node's own process (ehas_plant.runtime.launch): rclpy and the DDS participant before the node's module.

The twin check's window counts from the participant, so it runs while the module imports (issue 9's start).
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

FAKE_NODE = '''
import sys
import rclpy
ok_at_import = rclpy.ok()          # rclpy was initialised before this module was imported


def main(args, started=None):
    probe, since = started
    from sensor_msgs.msg import JointState   # a message type: its support loaded without the code generator
    print('generator', sorted(m for m in sys.modules if m.startswith(('rosidl_generator_py', 'lark'))
                               and sys.modules[m] is not None))
    print('init-before-import', ok_at_import, 'probe', probe.get_name(), 'args', args[1:])
    probe.destroy_node()
    rclpy.try_shutdown()
    return 7
'''


# a node whose main leaves what a normal interpreter exit would wait for or still do: a non-daemon thread
# asleep for a minute, an atexit callback, and buffered output (stdout is a pipe, PYTHONUNBUFFERED unset)
LINGERING_NODE = '''
import atexit
import threading
import time
import rclpy


def main(args, started=None):
    probe, since = started
    probe.destroy_node()
    rclpy.try_shutdown()
    threading.Thread(target=time.sleep, args=(60.0,), daemon=False).start()
    atexit.register(lambda: print('atexit ran'))
    print('buffered line')
    return 5
'''


def _launch(tmp_path, args: list[str], node: str = FAKE_NODE, timeout: float = 60) -> subprocess.CompletedProcess:
    (tmp_path / 'ehas_fake_node.py').write_text(node)
    code = (f'import sys\nsys.path.insert(0, {str(tmp_path)!r})\n'
            'from ehas_plant.runtime.launch import launch\n'
            f'launch("ehas_fake_node", {args!r})\n')
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', '91'))
    env.pop('PYTHONUNBUFFERED', None)
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=timeout, env=env)


def test_the_participant_is_made_before_the_node_module_is_imported(tmp_path):
    out = _launch(tmp_path, ['fake', '--ros-args', '-p', 'x:=1'])
    assert out.returncode == 7, out.stderr[-2000:]
    lines = out.stdout.split('\n')
    assert lines[0] == "generator ['rosidl_generator_py', 'rosidl_generator_py.import_type_support_impl']", lines[0]
    words = lines[1].split()
    assert words[:2] == ['init-before-import', 'True'], out.stdout
    assert words[2] == 'probe' and words[3].startswith('_ehas_start_'), out.stdout   # the hidden start node


def test_a_refused_params_file_ends_the_process_before_the_module_is_imported(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters: [1, 2\n')
    out = _launch(tmp_path, ['fake', '--ros-args', '--params-file', str(bad)])
    assert out.returncode == 2, (out.stdout, out.stderr[-2000:])
    assert 'init-before-import' not in out.stdout


def test_the_process_ends_with_the_code_of_main_without_the_interpreter_exit(tmp_path):
    """end_process: the atexit callbacks run and the output is flushed, then the process ends at once (a normal
    interpreter exit would wait a minute for the non-daemon thread)."""
    out = _launch(tmp_path, ['fake'], node=LINGERING_NODE, timeout=30)
    assert out.returncode == 5, out.stderr[-2000:]
    assert out.stdout.split('\n')[:2] == ['buffered line', 'atexit ran'], out.stdout

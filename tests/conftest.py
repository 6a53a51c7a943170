"""Shared fixtures of the test suite.

``graph``: the marker of the tests that start ROS 2 nodes (the modules in :data:`GRAPH_MODULES`). ``./ehas test``
runs the other tests first, on every core (pytest-xdist, a module per worker), then these one at a time: a
realtime graph measures itself against the wall clock and must not share the machine with the suite.

``ros2cli_bin``: the genuine ROS 2 Jazzy command line (ros2cli 0.32.2, from ``../shared/vendor``), installed
once per session into a temporary environment layered on the project's: a bare venv of the same base
interpreter whose ``.pth`` puts this environment's site-packages (rclpy, the message packages, ...) on its
path, so only ros2cli and its few dependencies are installed (measured: 25 s with build isolation off and
``wheel`` present, 62 s with pip's default isolated builds; a copy of the 820 MB ``.venv`` is slower and its
scripts keep their old ``#!`` lines). Skipped, saying why, where ``../shared/vendor`` does not exist (a
user's clone). The installed ``ros2`` finds our packages through AMENT_PREFIX_PATH as ``./ehas`` sets it.
"""
from __future__ import annotations

import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENDOR = ROOT.parent / 'shared' / 'vendor'

# the graphs the suite starts run one at a time, each in a domain of its own: their nodes look 0.5 s for a twin at
# start instead of 2 s (the discovery that look waits for took 0.03-0.45 s here with the run's loopback profile;
# docs/timing.md, "A one-cycle run's wall time"); the duplicate check's own tests set their windows
os.environ.setdefault('EHAS_DUPLICATE_CHECK_WINDOW', '0.5')

#: the test modules that start ROS 2 nodes (a graph, a node alone, the recorder, the CLI tools), and the machine
#: check, whose real-time loop and busy processes hold both CPUs
GRAPH_MODULES = frozenset({
    'test_bringup_signals', 'test_container', 'test_faults', 'test_graph_bad_messages', 'test_graph_condition',
    'test_graph_faults', 'test_graph_leg', 'test_graph_lockstep', 'test_graph_quadruped', 'test_graph_realtime', 'test_mcap_writer',
    'test_machine_check', 'test_message_costs',
    'test_node_lifecycle', 'test_node_parameters', 'test_recordings', 'test_replay', 'test_ros2cli',
    'test_topics_cli', 'test_two_hosts'})


def pytest_configure(config) -> None:
    config.addinivalue_line('markers', 'graph: starts ROS 2 nodes; ./ehas test runs these one at a time, after the '
                                       'rest (tests/conftest.py)')


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if item.module is not None and item.module.__name__.rsplit('.', 1)[-1] in GRAPH_MODULES:
            item.add_marker(pytest.mark.graph)


def path_without_ros2(path: str) -> str:
    """``path`` (a PATH value) without the directories that hold a ``ros2`` executable."""
    return os.pathsep.join(d for d in path.split(os.pathsep) if d and not os.access(os.path.join(d, 'ros2'), os.X_OK))


@pytest.fixture()
def ros_context():
    """An rclpy context of the test's own in this process, on a fresh ROS domain id (``(context, domain)``),
    shut down after the test."""
    import rclpy
    from rclpy.context import Context
    from run_processes import fresh_domain
    domain = fresh_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    yield ctx, domain
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope='session')
def ros2cli_bin(tmp_path_factory) -> Path:
    """The ``bin`` directory of a temporary environment with the genuine ``ros2`` (session-scoped)."""
    installer = VENDOR / 'install-ros2cli'
    if not installer.exists():
        pytest.skip(f'the genuine ROS 2 command line is not available here ({installer} does not exist)')
    if not os.environ.get('AMENT_PREFIX_PATH'):
        pytest.skip('needs the ./ehas environment (AMENT_PREFIX_PATH)')
    env_dir = tmp_path_factory.mktemp('ros2cli') / 'venv'
    base = getattr(sys, '_base_executable', sys.executable)
    subprocess.run([base, '-m', 'venv', '--without-pip', str(env_dir)], check=True, timeout=120)
    py = env_dir / 'bin' / 'python'
    purelib = subprocess.run([str(py), '-c', 'import sysconfig; print(sysconfig.get_paths()["purelib"])'],
                             check=True, capture_output=True, text=True, timeout=60).stdout.strip()
    ours = [p for p in site.getsitepackages() if p.startswith(sys.prefix)]
    Path(purelib, 'ehas_environment.pth').write_text('\n'.join(ours) + '\n')
    env = dict(os.environ, PIP_NO_BUILD_ISOLATION='0', PIP_DISABLE_PIP_VERSION_CHECK='1')
    steps = [[str(py), '-m', 'pip', 'install', '--quiet', 'wheel'], [str(installer), str(py)]]
    for cmd in steps:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        if proc.returncode != 0:
            pytest.fail(f'{" ".join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    ros2 = env_dir / 'bin' / 'ros2'
    check = subprocess.run([str(ros2), 'pkg', 'executables', 'ehas_plant'], capture_output=True, text=True,
                           timeout=60)
    assert 'ehas_plant plant' in check.stdout, check.stdout + check.stderr
    return ros2.parent

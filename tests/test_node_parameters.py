"""The nodes' ROS parameters (issue 11), against nodes started as the bringup starts them, from an rclpy client
in the test process: descriptors (type, unit, range, read-only), refused sets with their reason, the live gains
taking effect at the next tick and showing on /parameter_events, the planner's demand live until it starts,
undeclared parameters refused, a -p after the params file winning, a second node of the same name refused,
a rig file given as a params file explained."""
import math
import os
import subprocess
import time

import pytest
import yaml
from ehas_bringup.bringup import _node_specs, _write_params, effective_raw, find_executable, rig_topics
from ehas_plant.rig.description import load_rig, rig_path

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

DOMAIN = 201 + os.getpid() % 30
NODES = {'valve_controller': 'ehas_control', 'io_module': 'ehas_plant', 'plant': 'ehas_plant',
         'motion_planner': 'ehas_kinematics'}


def _env():
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


@pytest.fixture(scope='module')
def run_params(tmp_path_factory):
    """The params file of a lockstep PI run on the bench, written as the bringup writes it."""
    d = tmp_path_factory.mktemp('params')
    rig = load_rig('single_cylinder').with_options(controller='pi')
    specs = _node_specs(rig, 'lockstep', 3000, d / 'run.mcap')
    _write_params(d / 'params.yaml', effective_raw(rig), specs)
    return rig, d / 'params.yaml'


def _cmd(exe, params, *extra):
    return find_executable(NODES[exe], exe) + ['--ros-args', '--params-file', str(params), *extra]


def _start(exe, params, *extra):
    return subprocess.Popen(_cmd(exe, params, *extra), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=_env(),
                            text=True)


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stdout.read() if proc.stdout else ''


@pytest.fixture(scope='module')
def client():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node('param_test_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _call(client, srv_type, name, request, timeout=60.0):
    node, ex = client
    cli = node.create_client(srv_type, name)
    try:
        assert cli.wait_for_service(timeout_sec=timeout), f'no service {name}'
        fut = cli.call_async(request)
        ex.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), f'{name}: no answer'
        return fut.result()
    finally:
        node.destroy_client(cli)


def _set(client, node_name, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return _call(client, SetParameters, f'/{node_name}/set_parameters', req).results[0]


def _get(client, node_name, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    res = _call(client, GetParameters, f'/{node_name}/get_parameters', GetParameters.Request(names=list(names)))
    return [parameter_value_to_python(v) for v in res.values]


def _describe(client, node_name, *names):
    from rcl_interfaces.srv import DescribeParameters
    res = _call(client, DescribeParameters, f'/{node_name}/describe_parameters',
                DescribeParameters.Request(names=list(names)))
    return {d.name: d for d in res.descriptors}


def _forget(node):
    """Destroy the client's publishers and subscriptions (transient-local: a later test would get their samples)."""
    for pub in list(node.publishers):
        if pub.topic_name != '/parameter_events' and pub.topic_name != '/rosout':
            node.destroy_publisher(pub)
    for sub in list(node.subscriptions):
        node.destroy_subscription(sub)


def _spin_until(client, predicate, timeout=30.0):
    _node, ex = client
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        ex.spin_once(timeout_sec=0.05)
    return predicate()


def test_recorder_records_parameter_events(run_params):
    rig, _ = run_params
    assert '/parameter_events' in rig_topics(rig)


def test_controller_parameters_descriptors_refusals_and_live_gains(client, run_params):
    from rcl_interfaces.msg import ParameterEvent, ParameterType
    from rclpy.qos import qos_profile_parameter_events
    from ehas_plant.runtime.node_common import LOCKSTEP_QOS, channels_msg
    from ehas_plant.runtime.topics import TOPIC_DEMAND, TOPIC_MEASUREMENTS, command_channels, command_topic
    from sensor_msgs.msg import JointState
    rig, params = run_params
    proc = _start('valve_controller', params, '-r', '__node:=valve_controller')
    node, _ex = client
    try:
        d = _describe(client, 'valve_controller', 'rig.controller.gains.kp', 'rig.known.bulk_modulus', 'mode', 'ticks')
        kp = d['rig.controller.gains.kp']
        assert kp.type == ParameterType.PARAMETER_DOUBLE and not kp.read_only
        assert '[V/m]' in kp.description and 'range >= 0' in kp.description and 'live' in kp.description
        assert kp.floating_point_range[0].from_value == 0.0
        bm = d['rig.known.bulk_modulus']
        assert bm.read_only and '[Pa]' in bm.description and 'rig key known.bulk_modulus' in bm.description
        assert d['mode'].read_only and "choices ['lockstep', 'realtime']" in d['mode'].description
        assert d['ticks'].integer_range[0].from_value == 0

        # refused, with the reason
        r = _set(client, 'valve_controller', 'rig.controller.gains.kp', -5000.0)
        assert not r.successful and 'out of range' in r.reason, r.reason
        r = _set(client, 'valve_controller', 'mode', 'bogus')
        assert not r.successful and 'read-only' in r.reason, r.reason
        r = _set(client, 'valve_controller', 'rig.known.bulk_modulus', 1.0e9)
        assert not r.successful and 'read-only' in r.reason, r.reason
        r = _set(client, 'valve_controller', 'rig.controller.gains.kp', 200)        # an integer for a double
        assert not r.successful and 'type' in r.reason.lower(), r.reason
        assert _get(client, 'valve_controller', 'rig.controller.gains.kp', 'mode') == [rig.controller.gains.kp,
                                                                                       'lockstep']

        # live: the gain of the next tick
        events, commands = [], {}
        node.create_subscription(ParameterEvent, '/parameter_events', events.append, qos_profile_parameter_events)
        ch = command_channels('cylinder')
        node.create_subscription(JointState, command_topic('cylinder'),
                                 lambda m: commands.__setitem__(m.header.stamp.nanosec // 1_000_000, m), LOCKSTEP_QOS)
        pub_dem = node.create_publisher(JointState, TOPIC_DEMAND, LOCKSTEP_QOS)
        pub_meas = node.create_publisher(JointState, TOPIC_MEASUREMENTS, LOCKSTEP_QOS)
        e = 0.01

        def tick(k):
            ns = k * 1_000_000
            pub_dem.publish(channels_msg(['cylinder/y', 'cylinder/dy', 'cylinder/ddy', 'cylinder/dddy'],
                                         [e, 0.0, 0.0, 0.0], ns))
            pub_meas.publish(channels_msg(['cylinder/position', 'pump/pressure', 'pump/flow'], [0.0, 5e6, 1e-4], ns))
            assert _spin_until(client, lambda: k in commands, 60.0), f'no command for tick {k}'
            m = commands[k]
            return m.position[ch.index('cylinder/v_b')] / m.position[ch.index('cylinder/error')]

        ratio0 = tick(0)
        assert abs(ratio0 - rig.controller.gains.kp) < 1.0, ratio0      # K_P e + K_I dt e
        r = _set(client, 'valve_controller', 'rig.controller.gains.kp', 250.0)
        assert r.successful, r.reason
        ratio1 = tick(1)
        assert abs(ratio1 - 250.0) < 1.0, ratio1
        assert _spin_until(client, lambda: any(
            ev.node == '/valve_controller' and any(p.name == 'rig.controller.gains.kp' and p.value.double_value == 250.0
                                                   for p in ev.changed_parameters) for ev in events))
        assert proc.poll() is None
    finally:
        out = _stop(proc)
        _forget(node)
    assert 'now K_P 250' in out, out


def test_planner_demand_is_live_until_the_demand_starts(client, run_params):
    from ehas_plant.runtime.node_common import LOCKSTEP_QOS, stamp_of
    from ehas_plant.runtime.topics import TOPIC_DEMAND
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    rig, params = run_params
    node, _ex = client
    proc = _start('motion_planner', params)
    try:
        r = _set(client, 'motion_planner', 'rig.demand.frequency', 2.0)
        assert r.successful, r.reason
        r = _set(client, 'motion_planner', 'rig.demand.frequency', 1e6)    # validated like --freq
        assert not r.successful and 'at least 20' in r.reason, r.reason
        demand = {}
        node.create_subscription(JointState, TOPIC_DEMAND, lambda m: demand.__setitem__(m.header.stamp.nanosec, m),
                                 LOCKSTEP_QOS)
        pub = node.create_publisher(Clock, '/clock', LOCKSTEP_QOS)
        assert _spin_until(client, lambda: pub.get_subscription_count() > 0)
        pub.publish(Clock(clock=stamp_of(0)))
        assert _spin_until(client, lambda: 1_000_000 in demand, 60.0)
        a = rig.demand.amplitude
        assert demand[1_000_000].position[0] == pytest.approx(a * (1 - math.cos(2 * math.pi * 2.0 * 1e-3)), rel=1e-9)
        r = _set(client, 'motion_planner', 'rig.demand.frequency', 1.0)
        assert not r.successful and 'the demand is running' in r.reason, r.reason
    finally:
        _stop(proc)
        _forget(node)


def test_minus_p_after_the_params_file_wins(client, run_params):
    _rig, params = run_params
    proc = _start('io_module', params, '-p', 'ticks:=7')
    try:
        assert _get(client, 'io_module', 'ticks') == [7]
    finally:
        _stop(proc)
    proc = subprocess.Popen(find_executable('ehas_plant', 'io_module') + ['--ros-args', '-p', 'ticks:=7',
                            '--params-file', str(params)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=_env(), text=True)
    try:
        assert _get(client, 'io_module', 'ticks') == [3000]       # before the file: the file's value wins
    finally:
        _stop(proc)


def test_undeclared_parameter_in_the_params_file_stops_the_node_naming_it(tmp_path, run_params):
    _rig, params = run_params
    doc = yaml.safe_load(params.read_text())
    doc['/valve_controller']['ros__parameters']['gainz'] = 3
    bad = tmp_path / 'params.yaml'
    bad.write_text(yaml.safe_dump(doc))
    proc = subprocess.run(_cmd('valve_controller', bad), capture_output=True, text=True, timeout=120, env=_env())
    assert proc.returncode == 2
    assert "unknown parameter(s) ['gainz']" in proc.stderr and "'actuator'" in proc.stderr, proc.stderr


def test_rig_file_as_params_file_gets_a_sentence(tmp_path):
    path = rig_path('single_cylinder')
    proc = subprocess.run(_cmd('plant', path), capture_output=True, text=True, timeout=120, env=_env())
    assert proc.returncode == 2
    assert 'is a rig file, not a ROS params file' in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr


@pytest.mark.parametrize('hosted', [False, True], ids=['alone', 'in-a-container'])
def test_second_node_of_the_same_name_is_refused(client, run_params, hosted):
    """A second /plant, alone or in a container beside a node of a free name (whose twin check counts its
    window from the container's DDS participant, made before the hosted nodes' modules are imported), exits 2
    naming it; the first is unaffected, and nothing of the second stays on the graph."""
    from rclpy.node import Node
    _rig, params = run_params
    node, _ex = client
    # the first's own check (a short window) must be over before the second appears, or both see a twin
    first = _start('plant', params, '-p', 'graph_timeout:=300.0', '-p', 'duplicate_check_window:=0.5')
    try:
        assert _spin_until(client, lambda: ('plant', '/') in Node.get_node_names_and_namespaces(node), 60.0)
        time.sleep(2.0)
        assert first.poll() is None
        look = ['-p', 'duplicate_check_window:=10.0']
        cmd = (find_executable('ehas_bringup', 'rig_container') + ['io_module', 'plant', '--ros-args', '--params-file',
                                                                   str(params), *look]
               if hosted else _cmd('plant', params, *look))
        second = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=_env())
        assert second.returncode == 2, second.stderr
        # (a discovery window generous for a loaded machine: the new participant must discover the first)
        assert "another node named '/plant' is already running" in second.stderr, second.stderr
        time.sleep(0.5)
        assert first.poll() is None                 # the first one is unaffected

        def leftovers():
            return {n for n, _ns in Node.get_node_names_and_namespaces(node)
                    if n == 'io_module' or n.startswith('_ehas_start_')}
        assert _spin_until(client, lambda: not leftovers(), 20.0), leftovers()
    finally:
        out = _stop(first)
    assert 'already running' not in out


def test_the_clock_waits_for_every_loop_and_names_the_missing_one(client, run_params):
    """Readers matched are not enough: the plant waits for /ehas/ready from each node of ``wait_ready``. Here
    an io_module runs its loop and no planner exists: the plant never starts the clock and says whom it waits
    for, then gives up naming it."""
    _rig, params = run_params
    io = _start('io_module', params)
    try:
        plant = subprocess.run(_cmd('plant', params, '-p', 'wait_topics:=["/ehas/sensors=1"]',
                                    '-p', 'wait_ready:=["io_module","motion_planner"]', '-p', 'graph_timeout:=15.0'),
                               capture_output=True, text=True, timeout=180, env=_env())
    finally:
        _stop(io)
    out = plant.stdout + plant.stderr
    assert plant.returncode == 2, out
    assert 'starting the clock' not in out
    assert "no publisher of /ehas/ready (a running loop) in ['motion_planner']" in out, out
    assert "loops not yet running ['motion_planner']" in out, out

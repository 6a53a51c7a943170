"""The real node graph (separate processes, started like ``./ehas run``) in lockstep.

Reads the MCAP back with ``rosbags`` (independent of our reader) and checks every
recorded sample against the offline simulator, then that ``analyze`` of the
recording prints the simulator's indices.
"""
import os

import numpy as np
import pytest
from ehas_bringup.analysis.run import analyze
from ehas_bringup.bringup import run_graph
from ehas_bringup.analysis.run_data import evaluate
from ehas_bringup.offline.simulator import simulate
from ehas_plant.rig.description import load_rig
from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, command_topic
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


def _read(mcap):
    """topic -> list of (stamp_ns, message) decoded by rosbags, in recording order."""
    out = {}
    with AnyReader([mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = getattr(msg, 'header', None)
            ns = stamp.stamp.sec * 10**9 + stamp.stamp.nanosec if stamp is not None else None
            out.setdefault(conn.topic, []).append((ns, msg))
    return out


@pytest.fixture(scope='module', params=['osffpi', 'pi'])
def lockstep_run(request, tmp_path_factory):
    rig = load_rig('single_cylinder').with_options(controller=request.param, frequency=1.0, cycles=3)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp(request.param), progress=False)
    assert res.ok, res.problems
    return rig, res


def test_every_recorded_sample_equals_the_offline_simulator(lockstep_run):
    """3 cycles at 1 Hz: each topic has one message per tick, each value equal to ehas sim (1e-12)."""
    rig, res = lockstep_run
    sim = simulate(rig)
    n = len(sim)
    data = _read(res.mcap)
    act = rig.actuators[0].name
    checks = {
        TOPIC_DEMAND: ('yd', 'yd1', 'yd2', 'yd3'),
        TOPIC_MEASUREMENTS: ('y', 'p_pump', 'q_pump'),
        command_topic(act): ('voltage', None, 'v_f0', 'v_fl', 'v_fbeta', 'v_b', 'error', 'p_pump_est', 'p_cap_est',
                             'p_rod_est'),
        TOPIC_COIL: ('coil',),
        TOPIC_PLANT_STATE: ('true_y', 'true_v', 'true_pc', 'true_pr', 'spool', 'true_pp', 'true_qp'),
    }
    for topic, cols in checks.items():
        msgs = data[topic]
        assert len(msgs) == n, f'{topic}: {len(msgs)} messages for {n} ticks'
        stamps = np.array([s for s, _ in msgs])
        assert np.array_equal(stamps, np.arange(n) * 1_000_000), topic
        values = np.array([list(m.position) for _, m in msgs])
        for j, c in enumerate(cols):
            if c is not None:
                np.testing.assert_allclose(values[:, j], sim[c], rtol=0, atol=1e-12, err_msg=f'{topic} {c}')
    assert len(data['/clock']) >= n


def test_analyze_of_the_recording_prints_the_simulator_indices(lockstep_run):
    """ehas analyze RUN.mcap gives the same indices as ehas sim for the same rig and demand."""
    rig, res = lockstep_run
    got = analyze(res.mcap)
    want = evaluate(simulate(rig))
    for k, v in want['indices'].items():
        assert got['indices'][k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
    assert got['power_saved_w'] == pytest.approx(want['power_saved_w'], rel=1e-12)
    assert got['message_counts']['cmd'] == want['ticks']


def test_every_node_exited_cleanly(lockstep_run):
    """The bringup stopped every node with SIGINT and none failed."""
    _rig, res = lockstep_run
    assert set(res.exit_codes) == {'recorder', 'io_module', 'valve_controller', 'motion_planner', 'plant'}
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes


def test_the_run_ended_on_the_plants_word_and_kept_each_process_start_cpu(lockstep_run):
    """The plant said its last samples were acknowledged (the bringup's end-of-run mark, before its own exit),
    and the run kept the CPU each process had used by the first tick (``./ehas bench`` prints it)."""
    from ehas_bringup.bringup import RUN_ENDED_MARK
    _rig, res = lockstep_run
    assert RUN_ENDED_MARK in (res.run_dir / 'logs' / 'plant.log').read_bytes()
    assert set(res.start_cpu_s) == set(res.exit_codes) and all(c > 0 for c in res.start_cpu_s.values())


# --- arrangements (issue 9): the rig's nodes composed in one rig_container process ----------------------

def _sim_columns(rig):
    """topic -> the simulator's column of each channel (None: not compared), for any number of actuators."""
    names = [a.name for a in rig.actuators]
    one = len(names) == 1 and rig.plan is None
    pre = (lambda a: '') if one else (lambda a: f'{a}/')
    cmd = ('voltage', None, 'v_f0', 'v_fl', 'v_fbeta', 'v_b', 'error', 'p_pump_est', 'p_cap_est', 'p_rod_est')
    checks = {
        TOPIC_DEMAND: [pre(a) + c for a in names for c in ('yd', 'yd1', 'yd2', 'yd3')],
        TOPIC_MEASUREMENTS: [pre(a) + 'y' for a in names] + ['p_pump', 'q_pump'],
        TOPIC_COIL: [pre(a) + 'coil' for a in names],
        TOPIC_PLANT_STATE: [pre(a) + c for a in names for c in ('true_y', 'true_v', 'true_pc', 'true_pr', 'spool')]
        + ['true_pp', 'true_qp'],
    }
    checks.update({command_topic(a): [pre(a) + c if c else None for c in cmd] for a in names})
    return checks


@pytest.fixture(scope='module', params=[('single_cylinder', 1, 'composed'), ('bench_bank', 2, 'composed'),
                                        ('bench_bank', 2, 'composed-all'), ('bench_bank', 2, 'process-per-node')],
                ids=lambda p: f'{p[0]}-{p[1]}-{p[2]}')
def arranged_run(request, tmp_path_factory):
    name, valves, arrangement = request.param
    rig = load_rig(name)
    if name == 'bench_bank':
        rig = rig.with_overrides({'bank.valves': valves})
    rig = rig.with_options(controller='osffpi', frequency=1.0, cycles=2)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp(f'{name}_{arrangement}'), progress=False,
                    arrangement=arrangement)
    assert res.ok, res.problems
    return rig, arrangement, res


def assert_records_the_simulator(rig, mcap):
    """Each rig topic of a lockstep recording has one message per tick, every value bit for bit ehas sim's."""
    sim = simulate(rig)
    n = len(sim)
    data = _read(mcap)
    for topic, cols in _sim_columns(rig).items():
        msgs = data[topic]
        assert len(msgs) == n, f'{topic}: {len(msgs)} messages for {n} ticks'
        assert np.array_equal(np.array([s for s, _ in msgs]), np.arange(n) * 1_000_000), topic
        values = np.array([list(m.position) for _, m in msgs])
        for j, c in enumerate(cols):
            if c is not None:
                assert np.array_equal(values[:, j], sim[c]), f'{topic} channel {j} ({c}) differs from ehas sim'


def test_every_arrangement_records_the_simulator_sample_for_sample(arranged_run):
    """2 cycles at 1 Hz, one process per node or composed: each rig topic has one message per tick, every
    recorded value bit for bit ehas sim's (the composed container's in-process hops change no number)."""
    rig, _arrangement, res = arranged_run
    assert_records_the_simulator(rig, res.mcap)


def test_every_arrangement_runs_the_same_nodes_and_exits_cleanly(arranged_run):
    """Composed: two processes (recorder, rig_container hosting every rig node under its own name, as the
    params file's sections and the container's log say); composed-all: the container alone, the recorder hosted
    too; a process per node: one per node. All exit 0."""
    rig, arrangement, res = arranged_run
    names = [a.name for a in rig.actuators]
    controllers = ['valve_controller'] if len(names) == 1 else [f'valve_controller_{a}' for a in names]
    nodes = {'io_module', 'motion_planner', 'plant', *controllers}
    if arrangement in ('composed', 'composed-all'):
        alone = {'recorder'} if arrangement == 'composed' else set()
        assert set(res.exit_codes) == alone | {'rig_container'}
        log = (res.run_dir / 'logs' / 'rig_container.log').read_text()
        hosted = log.split('container of ')[1].split('(')[1].split(')')[0].split(', ')
        assert set(hosted) == nodes | ({'recorder'} - alone)
    else:
        assert set(res.exit_codes) == {'recorder', *nodes}
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes


def test_one_real_time_factor_per_run(lockstep_run):
    """The plant's figure (its ticks over their wall time, first tick to last) is in the recording at full
    precision and is the one its log prints; the summary, --json and the bench read it from there."""
    import re
    from ehas_bringup.recording.mcap_reader import run_complete
    rig, res = lockstep_run
    done = run_complete(res.mcap)
    assert done is not None and done['mode'] == 'lockstep'
    assert done['ticks'] == len(simulate(rig))
    assert done['realtime_factor'] == pytest.approx(done['ticks'] * rig.timing.tick / done['wall_time_s'], rel=1e-12)
    log = (res.run_dir / 'logs' / 'plant.log').read_text()
    m = re.search(r'run complete: (\d+) ticks in ([0-9.]+) s wall \(([0-9.]+) ticks/s, ([0-9.]+)x real time', log)
    assert m, log
    assert int(m.group(1)) == done['ticks']
    assert float(m.group(4)) == pytest.approx(round(done['realtime_factor'], 3), abs=1e-9)

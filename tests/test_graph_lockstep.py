"""The real node graph (separate processes, started like ``./ehas run``) in lockstep.

Reads the MCAP back with ``rosbags`` (independent of our reader) and checks every
recorded sample against the offline simulator, then that ``analyze`` of the
recording prints the simulator's indices.
"""
import os

import numpy as np
import pytest
from ehas_bringup.analysis import analyze
from ehas_bringup.bringup import run_graph
from ehas_bringup.simulator import evaluate, simulate
from ehas_plant.rig import load_rig
from ehas_plant.topics import TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, command_topic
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

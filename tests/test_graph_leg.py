"""The serial leg's node graph in lockstep (issue 8): plant, io_module, two valve_controllers, the
motion_planner (foot plan + IK) and the forward_kinematics node, recorded to MCAP.

Read back with ``rosbags`` (independent of our reader): every 1 kHz topic carries one message per
tick, and every recorded value equals ``./ehas sim`` on the same rig (bit for bit).
"""
import os

import numpy as np
import pytest
from ehas_bringup.analysis.run import analyze
from ehas_bringup.bringup import run_graph
from ehas_bringup.analysis.run_data import evaluate
from ehas_bringup.offline.simulator import simulate
from ehas_plant.rig.description import load_rig
from ehas_plant.runtime.topics import (TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, TOPIC_TASK_DEMAND,
                                       TOPIC_TASK_MEASURED, command_topic)
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


def _read(mcap):
    """topic -> (stamps [ns], values (n, channels)) decoded by rosbags, in recording order."""
    out = {}
    with AnyReader([mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype != 'sensor_msgs/msg/JointState':
                continue
            s, v = out.setdefault(conn.topic, ([], []))
            s.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            v.append(np.asarray(msg.position, dtype=float))
    return {k: (np.array(s), np.array(v)) for k, (s, v) in out.items()}


@pytest.fixture(scope='module')
def leg_run(tmp_path_factory):
    # the circle at 1 Hz for one cycle after a 0.5 s hold: 1500 ticks
    rig = load_rig('serial_leg').with_overrides({'plan.settle_time': 0.5}).with_options(
        controller='osffpid', plan='circle', frequency=1.0, cycles=1)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('leg'), progress=False)
    assert res.ok, res.problems
    return rig, res


def test_every_1khz_topic_has_one_message_per_tick_equal_to_the_simulator(leg_run):
    rig, res = leg_run
    sim = simulate(rig)
    n = len(sim)
    data = _read(res.mcap)
    names = [a.name for a in rig.actuators]
    cmd_cols = ('voltage', None, 'v_f0', 'v_fl', 'v_fbeta', 'v_b', 'error', 'p_pump_est', 'p_cap_est', 'p_rod_est')
    checks = {
        TOPIC_DEMAND: [f'{a}/{c}' for a in names for c in ('yd', 'yd1', 'yd2', 'yd3')],
        TOPIC_MEASUREMENTS: [f'{a}/y' for a in names] + ['p_pump', 'q_pump'],
        TOPIC_TASK_DEMAND: ['foot/x_d', 'foot/z_d', 'foot/dx_d', 'foot/dz_d'],
        TOPIC_TASK_MEASURED: ['foot/x', 'foot/z'],
        TOPIC_COIL: [f'{a}/coil' for a in names],
        TOPIC_PLANT_STATE: [f'{a}/{c}' for a in names for c in ('true_y', 'true_v', 'true_pc', 'true_pr', 'spool')]
        + ['true_pp', 'true_qp', None, 'true/foot/x', 'true/foot/z', 'true/joint/alpha', 'true/joint/beta'],
    }
    checks.update({command_topic(a): [f'{a}/{c}' if c else None for c in cmd_cols] for a in names})
    for topic, cols in checks.items():
        stamps, values = data[topic]
        assert len(stamps) == n, f'{topic}: {len(stamps)} messages for {n} ticks'
        assert np.array_equal(stamps, np.arange(n) * 1_000_000), topic
        for j, c in enumerate(cols):
            if c is not None:
                assert np.array_equal(values[:, j], sim[c]), f'{topic} channel {j} ({c}) differs from ehas sim'


def test_analyze_of_the_leg_recording_gives_the_simulator_table_4_1(leg_run):
    rig, res = leg_run
    want = evaluate(simulate(rig))
    got = analyze(res.mcap)
    assert set(got['indices']) == {'IAE_f', 'RMSE_f', 'IAE_l', 'RMSE_l', 'IAE_u', 'RMSE_u', 'CE_l', 'CE_u',
                                   'TV_l', 'TV_u'}
    for k, v in want['indices'].items():
        assert got['indices'][k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
    assert got['message_counts']['task_meas'] == want['ticks']

"""The quadruped's node graph in lockstep (issue 10): the plant, the io_module, twelve valve_controllers, the
motion_planner (body plan + the twelve strokes' IK) and the forward_kinematics node, with the recorder, all in
one container (``--arrangement composed-all``), or all but the plant in it and the plant its own process
(``plant-apart``, the quadruped's default: the coil and the sensors then cross processes through DDS), recorded to
MCAP.

Read back with ``rosbags`` (independent of our reader), every 1 kHz topic carries one message per tick, and
every recorded channel equals ``./ehas sim`` on the same rig bit for bit, matched by its channel name.
"""
import os

import numpy as np
import pytest
from ehas_bringup.analysis.run import analyze, load_run
from ehas_bringup.bringup import run_graph
from ehas_bringup.reports.quadruped import evaluate_quadruped
from ehas_bringup.offline.simulator import simulate
from ehas_kinematics.plans.motion import QuadrupedTaskKinematics, controller_phases
from ehas_plant.rig.description import load_rig
from ehas_plant.runtime.node_common import SampleTicks
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

#: channels a recording carries that ``ehas sim`` has no column for (the graph's own bookkeeping)
GRAPH_ONLY = ('/unsaturated', '/command_latency', 'pump/valve_flow')


def _read(mcap):
    """topic -> (stamps [ns], channel names, values (n, channels)) of every JointState topic, by rosbags."""
    out = {}
    with AnyReader([mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            if conn.msgtype != 'sensor_msgs/msg/JointState':
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            s, names, v = out.setdefault(conn.topic, ([], list(msg.name), []))
            s.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            v.append(np.asarray(msg.position, dtype=float))
    return {k: (np.array(s), n, np.array(v)) for k, (s, n, v) in out.items()}


def sim_column(topic: str, name: str) -> str | None:
    """The ``ehas sim`` column of a recorded channel (None: a graph-only channel)."""
    if any(name.endswith(g) or name == g for g in GRAPH_ONLY):
        return None
    actuator, _, quantity = name.partition('/')
    if topic == '/ehas/sensors':
        return None                              # the raw LVDT volts: the measurements topic carries them scaled
    if topic == '/ehas/demand':
        return f'{actuator}/' + {'y': 'yd', 'dy': 'yd1', 'ddy': 'yd2', 'dddy': 'yd3'}[quantity]
    if topic == '/ehas/measurements':
        return {'pump/pressure': 'p_pump', 'pump/flow': 'q_pump'}.get(name, f'{actuator}/y')
    if topic == '/ehas/task/demand':
        return f'{name}_d'
    if topic == '/ehas/plant/state':
        if actuator == 'pump':
            return {'pressure': 'true_pp', 'flow': 'true_qp'}[quantity]
        plain = {'position': 'true_y', 'velocity': 'true_v', 'cap_pressure': 'true_pc', 'rod_pressure': 'true_pr',
                 'spool': 'spool'}
        return f'{actuator}/{plain[quantity]}' if quantity in plain and '_' in actuator and \
            not actuator.startswith('foot') else f'true/{name}'
    return name                                  # commands, coil, task/measured: the sim's own names


@pytest.fixture(scope='module', params=['composed-all', 'plant-apart'])
def quadruped_run(request, tmp_path_factory):
    # the 0.2 Hz heave, 0.3 s standing then a tenth of a cycle down: 800 ticks under OSFFPID, every integral
    # started at its valve's rest holding voltage (integral_start: holding, solved in the container as in sim)
    rig = load_rig('quadruped').with_overrides({'plan.settle_time': 0.3}).with_options(
        controller='osffpid', plan='heave', frequency=0.2, cycles=0.1)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('quadruped'), progress=False,
                    arrangement=request.param)
    assert res.ok, res.problems
    return rig, res


def test_every_1khz_topic_has_one_message_per_tick_equal_to_the_simulator(quadruped_run):
    rig, res = quadruped_run
    sim = simulate(rig)
    n = len(sim)
    data = _read(res.mcap)
    names = [a.name for a in rig.actuators]
    want = {'/ehas/sensors', '/ehas/measurements', '/ehas/demand', '/ehas/task/demand', '/ehas/task/measured',
            '/ehas/coil', '/ehas/plant/state', *[f'/ehas/{a}/command' for a in names]}
    assert want <= set(data), sorted(want - set(data))
    compared = 0
    for topic in sorted(want):
        stamps, channels, values = data[topic]
        assert len(stamps) == n, f'{topic}: {len(stamps)} messages for {n} ticks'
        assert np.array_equal(stamps, np.arange(n) * 1_000_000), topic
        for j, name in enumerate(channels):
            col = sim_column(topic, name)
            if col is None:
                continue
            assert col in sim.columns, f'{topic} channel {name!r}: no sim column {col!r}'
            assert np.array_equal(values[:, j], sim[col]), f'{topic} channel {name!r} differs from ehas sim ({col})'
            compared += 1
    assert compared >= 12 * (4 + 1 + 9 + 1 + 5) + 30, compared     # every valve's channels and the task's


def test_analyze_of_the_quadruped_recording_gives_the_simulator_indices(quadruped_run):
    rig, res = quadruped_run
    want = evaluate_quadruped(simulate(rig))['indices']
    got = analyze(res.mcap)['indices']
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k


def _equal_to_simulator(rig, res, topics) -> int:
    """Every channel of ``topics`` in the run's MCAP equals ``ehas sim`` of ``rig`` bit for bit; the count."""
    sim = simulate(rig)
    n = len(sim)
    data = _read(res.mcap)
    compared = 0
    for topic in topics:
        stamps, channels, values = data[topic]
        assert len(stamps) == n, f'{topic}: {len(stamps)} messages for {n} ticks'
        for j, name in enumerate(channels):
            col = sim_column(topic, name)
            if col is not None:
                assert np.array_equal(values[:, j], sim[col]), f'{topic} channel {name!r} differs from ehas sim'
                compared += 1
    return compared


def test_the_foothold_registration_runs_in_lockstep_as_in_the_simulator(tmp_path):
    """plan.foothold_registration = touchdown: the planner waits for each touchdown's measurement, and the
    demands after it (and the forward kinematics' body estimate) move the registered footholds, in the graph
    exactly as in ``ehas sim``. A quick static walk from standing (0.5 s phases: the feet land up to the
    registration limit off their plan, so every offset is visible)."""
    rig = load_rig('quadruped').with_overrides({
        'plan.static_walk_start': 'standing', 'plan.settle_time': 0.1, 'plan.phase_time': 0.5,
        'plan.static_walk_sway': 0.08, 'plan.lift': 0.02, 'plan.foothold_registration': 'touchdown'}).with_options(
        controller='pid', plan='static_walk')
    res = run_graph(rig, mode='lockstep', run_root=tmp_path, progress=False, arrangement='composed-all')
    assert res.ok, res.problems
    compared = _equal_to_simulator(rig, res, ('/ehas/demand', '/ehas/task/demand', '/ehas/task/measured',
                                              '/ehas/coil', '/ehas/plant/state'))
    assert compared >= 12 * 4 + 12 + 30, compared
    # the registrations moved the demands: foot 4's X demand jumps after its touchdown (tick 1100)
    sim = simulate(rig)
    jump = np.abs(np.diff(sim['foot4/x_d']))
    assert jump[1100] > 1e-2 > 1e-3 > np.max(np.delete(jump, 1100)), (jump[1100], np.max(np.delete(jump, 1100)))


def test_a_realtime_walk_counts_the_plans_ticks_from_the_first_measurement(tmp_path):
    """Realtime stamps are wall-clock times. The forward kinematics and the phased valve controllers count the
    plan's tick from the rig's first measurement (``SampleTicks``), as the motion planner and the plant do, so
    the OSFFPID valves run the initialisation ramp and the hold on PID and their feedforward enters at the
    plan's switch time, and the recorded body estimate uses the footholds of its own tick. (Before, the tick of
    a wall-clock stamp lay past the plan's end: the feedforward ran from the first tick and the body estimate
    used the final footholds.) A quick representative walk: 1 s ramp, 0.5 s hold, 0.5 s phases."""
    rig = load_rig('quadruped').with_overrides({
        'plan.init_time': 1.0, 'plan.hold_time': 0.5, 'plan.phase_time': 0.5, 'plan.dwell': 0.2,
        'plan.lift': 0.02}).with_options(controller='osffpid', plan='walk_representative')
    res = run_graph(rig, mode='realtime', run_root=tmp_path, progress=False, arrangement='composed-all')
    assert res.ok, res.problems
    data, _ = load_run(res.mcap)
    cols = data.columns
    t = np.asarray(cols['t'])
    switch = next(t0 for t0, label in controller_phases(rig) if label == 'selected')
    before, after = t < switch - 0.005, t > switch + 0.005
    assert before.sum() > 1000 and after.sum() > 500, (before.sum(), after.sum())
    for name in (a.name for a in rig.actuators if not a.name.startswith('transverse')):
        v_f0 = np.asarray(cols[f'{name}/v_f0'])
        assert not np.any(v_f0[before]), f'{name}: feedforward before the switch at {switch} s'
        assert np.count_nonzero(v_f0[after]) > 300, f'{name}: no feedforward after the switch (the body phase moves all)'
    # the body estimate on its own tick's footholds, checked message by message and independent of how well the
    # run kept time: each recorded /ehas/task/measured equals the forward kinematics of the recorded strokes of
    # the same stamp at the tick counted from the first measurement (the bug, the tick of a wall-clock stamp,
    # used the plan's final footholds: 4.9 times the simulator's IAE_com_x)
    rec = _read(res.mcap)
    m_stamps, _, m_vals = rec['/ehas/measurements']
    t_stamps, t_names, t_vals = rec['/ehas/task/measured']
    fk = QuadrupedTaskKinematics(rig)
    assert t_names == list(fk.channels)
    n = len(rig.actuators)
    ticks = SampleTicks('realtime', int(round(rig.timing.tick * 1e9)))
    task_of = {int(st): v for st, v in zip(t_stamps, t_vals)}
    compared = 0
    for st, v in zip(m_stamps, m_vals):
        k = ticks.of(int(st))
        if int(st) in task_of:
            np.testing.assert_array_equal(task_of[int(st)], fk.forward(list(v[:n]), k), err_msg=f'tick {k}')
            compared += 1
    assert compared >= 0.95 * len(m_stamps) and compared == len(t_stamps), (compared, len(m_stamps), len(t_stamps))

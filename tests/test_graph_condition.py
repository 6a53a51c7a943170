"""Condition monitoring in the ROS graph (issue 4): the controller node's /diagnostics verdicts on a worn rig.

A lockstep run of ``single_cylinder_piston_wear`` (a piston-clearance fault at t = 4 s, 8 cycles at 1 Hz).
The MCAP is read back with ``rosbags``; the node's per-cycle statuses must escalate OK -> WARN -> ERROR
with the cause named, and equal the offline replay of the same monitor over the recorded commands.
"""
import os

import pytest
from ehas_bringup.analysis.run import condition_trend, load_run
from ehas_bringup.bringup import run_graph
from ehas_plant.rig.description import load_rig
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

NAME = 'valve_controller/cylinder/condition'


def _condition_statuses(mcap):
    """(level, message, values) of every condition status on /diagnostics, in recording order."""
    out = []
    with AnyReader([mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if st.name == NAME:
                    level = st.level if isinstance(st.level, int) else int.from_bytes(bytes(st.level), 'little')
                    out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out


@pytest.fixture(scope='module')
def worn_run(tmp_path_factory):
    rig = load_rig('single_cylinder_piston_wear')
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('worn'), progress=False)
    assert res.ok, res.problems
    return rig, res


def test_node_escalates_and_names_piston_clearance(worn_run):
    rig, res = worn_run
    sts = _condition_statuses(res.mcap)
    by_cycle = {int(v['cycle']): (lv, msg, v) for lv, msg, v in sts}
    fault_cycle = int(rig.actuators[0].ageing.fault_time * rig.demand.frequency)
    # the node closes a cycle when the next one starts: cycles 0 .. n-2 of an n-cycle run
    assert sorted(by_cycle) == list(range(int(rig.demand.cycles) - 1))
    assert all(by_cycle[c][0] == 0 for c in by_cycle if c < fault_cycle)
    warn = min(c for c in by_cycle if by_cycle[c][0] >= 1)
    err = min(c for c in by_cycle if by_cycle[c][0] == 2)
    assert fault_cycle <= warn <= fault_cycle + 1 and warn < err <= warn + 1
    for c in by_cycle:
        if by_cycle[c][0]:
            assert by_cycle[c][2]['likely_cause'].startswith('piston clearance:')
            assert 'piston clearance' in by_cycle[c][1]


def test_node_verdicts_equal_the_offline_replay(worn_run):
    _rig, res = worn_run
    node = {int(v['cycle']): (lv, v['likely_cause']) for lv, _m, v in _condition_statuses(res.mcap)}
    run, _raw = load_run(res.mcap)
    replay = {s.cycle: (s.level, s.likely_cause) for s in condition_trend(run)}
    assert node and all(replay[c] == node[c] for c in node)

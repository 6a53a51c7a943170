"""The realtime graph (wall-clock 1 kHz): a run completes, records every plant tick, and ``analyze`` scores
only the span the plant ran (after its last tick the io_module and the controller keep going on the
frozen rig until the bringup stops them; those commands never reach a plant)."""
import os

import numpy as np
import pytest
from ehas_bringup.analysis.run import load_run
from ehas_bringup.bringup import run_graph
from ehas_plant.rig.description import load_rig

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


@pytest.fixture(scope='module')
def realtime_run(tmp_path_factory):
    rig = load_rig('single_cylinder').with_options(frequency=1.0, cycles=2)
    res = run_graph(rig, mode='realtime', run_root=tmp_path_factory.mktemp('rt'), progress=False)
    assert res.ok, res.problems
    return rig, res


def test_every_plant_tick_is_recorded(realtime_run):
    """The recorder keeps every tick the plant ran, one true-state message each (read from the file, whatever
    the control loop did)."""
    from ehas_bringup.checks.faults import _stamps
    from ehas_plant.runtime.topics import TOPIC_PLANT_STATE
    rig, res = realtime_run
    stamps = [s for s, _ in _stamps(res.mcap, TOPIC_PLANT_STATE)]
    assert len(stamps) == len(set(stamps)) == round(rig.demand.cycles / rig.demand.frequency / rig.timing.tick)


def test_analysis_scores_only_the_plant_span(realtime_run):
    rig, res = realtime_run
    from ehas_bringup.checks.faults import held_rate
    from ehas_plant.runtime.topics import TOPIC_MEASUREMENTS, TOPIC_SENSORS
    held = held_rate(res.mcap, rig.timing.tick, 2**62, (TOPIC_SENSORS, TOPIC_MEASUREMENTS))
    if held is None or held < 0.9:
        # the loop never closed in a 2 s run when the io_module kept well under its ticks (seen on this 2-core
        # machine, the graph at 1.9 of 2 cores): then there is no command to score
        pytest.skip(f'the machine did not hold the plant and the io_module at 1 kHz ({held} of the ticks of the '
                    f'slower loop recorded)')
    run, raw = load_run(res.mcap)
    assert raw['join'].startswith('zero-order hold')
    state = raw['all_stamps']['state']
    assert state[0] <= raw['stamps'][0] and raw['stamps'][-1] <= state[-1]
    assert np.all(np.isfinite(run['error']))
    # one scored row per plant tick holds only where the plant kept the io_module's 1 kHz; a plant that fell
    # behind (its overruns) leaves several io samples per tick inside its span
    from ehas_bringup.recording.mcap_reader import run_complete
    done = run_complete(res.mcap)
    if done is None or done['overruns'] > 0.1 * done['ticks']:
        pytest.skip(f"the machine did not hold the plant at 1 kHz ({done and done['overruns']} overruns in "
                    f"{done and done['ticks']} ticks): the row count is then not the plant's")
    assert len(run) <= len(state) + 5


def test_the_plants_normal_end_trips_no_sensor_watchdog(realtime_run):
    """After the plant's last tick (its ``run complete`` status) the io_module ends its loop: the silence that
    follows is the run's end, not a lost plant, so no ``no sensor sample`` ERROR is recorded after it."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    _rig, res = realtime_run
    order = []
    with AnyReader([res.mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, _t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if (st.name, st.message) == ('plant', 'run complete'):
                    order.append('complete')
                elif st.name == 'io_module' and st.message.startswith('no sensor sample'):
                    order.append('sensor watchdog')
    assert 'complete' in order
    assert 'sensor watchdog' not in order[order.index('complete'):], order

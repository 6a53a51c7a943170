"""Rig input as the user writes it (issue 11): unknown keys refused with the valid ones, errors naming the key
as written (``known.bulk_modulus``, ``--set rig.nosuch``), a demand the tick cannot represent or the stroke
cannot hold refused before anything starts (exit 2); the condition monitor fed only by a ticking plant."""
import math

import pytest
from ehas_bringup.cli import main
from ehas_control.laws.controllers import VoltageCommand
from ehas_control.monitoring.gate import GatedMonitor
from ehas_control.monitoring.monitor import OK, ConditionMonitor
from ehas_plant.errors import ConfigError, RigError
from ehas_plant.rig.description import MIN_TICKS_PER_PERIOD, available_rigs, load_rig


def _cli(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr().err


@pytest.mark.parametrize('item, words', [
    ('rig.nosuch=1', ["--set rig.nosuch=1:", "'rig': unknown key(s) ['nosuch']", "valid keys are ['ageing'"]),
    ('known.bulk_modulus=-1', ["--set known.bulk_modulus=-1:", "parameter 'known.bulk_modulus' = -1 Pa must be > 0"]),
    ('known.cylinder.nosuch=1', ["'known.cylinder': unknown key(s) ['nosuch']", "'bore'"]),
    ('rig.model.cylinder.bore=-1', ["parameter 'rig.model.cylinder.bore' = -1 m must be > 0"]),
    ('rig.effects.nosuch=2', ["'rig.effects': unknown key(s) ['nosuch']", "'spool_bandwidth'"]),
    ('identified.osff.cylinder.bore=-2', ["parameter 'identified.osff.cylinder.bore' = -2 m"]),
    ('rig.effectz.x=1', ["--set rig.effectz.x=1:", "'rig': unknown key(s) ['effectz']"]),
])
def test_set_names_the_key_as_written_and_exits_2(capsys, item, words):
    code, err = _cli(capsys, 'sim', '--cycles', '0.1', '--set', item)
    assert code == 2
    for w in words:
        assert w in err, err
    assert 'Traceback' not in err


def test_rig_file_unknown_keys_inside_sections_are_refused(tmp_path):
    base = tmp_path / 'r.yaml'
    base.write_text('extends: single_cylinder\nrig: {effectz: {}}\n')
    with pytest.raises(ConfigError, match=r"'rig': unknown key\(s\) \['effectz'\]; valid keys are"):
        load_rig(str(base))
    act = tmp_path / 'a.yaml'
    act.write_text('extends: single_cylinder\nactuators: [{name: cylinder, rig: {nosuch: 1}}]\n')
    with pytest.raises(ConfigError, match=r"'actuators.cylinder.rig': unknown key\(s\) \['nosuch'\]"):
        load_rig(str(act))
    own = tmp_path / 'o.yaml'      # an actuator's own layer is named as such
    own.write_text('extends: single_cylinder\nactuators: [{name: cylinder, known: {bulk_modulus: -5}}]\n')
    with pytest.raises(ConfigError, match=r"parameter 'actuators.cylinder.known.bulk_modulus' = -5 Pa"):
        load_rig(str(own))


@pytest.mark.parametrize('verb', ['sim', 'run'])
def test_demand_the_tick_cannot_represent_is_refused_before_start(capsys, verb):
    code, err = _cli(capsys, verb, '--freq', '1e6', '--cycles', '1')
    assert code == 2
    assert "parameter 'demand.frequency' = 1e+06 Hz" in err and f'at least {MIN_TICKS_PER_PERIOD}' in err, err


@pytest.mark.parametrize('verb', ['sim', 'run'])
def test_demand_beyond_the_stroke_is_refused_before_start(capsys, verb):
    code, err = _cli(capsys, verb, '--amplitude', '0.15', '--cycles', '1')
    assert code == 2
    assert "parameter 'demand.amplitude' = 0.15 m" in err and "0.2 m stroke of actuator 'cylinder'" in err, err


def test_demand_limits_are_where_they_say():
    rig = load_rig('single_cylinder')
    f_max = 1.0 / (MIN_TICKS_PER_PERIOD * rig.timing.tick)
    assert rig.with_options(frequency=0.8 * f_max).frequency == pytest.approx(0.8 * f_max)
    with pytest.raises(ConfigError, match='demand.frequency'):
        rig.with_options(frequency=1.2 * f_max)
    stroke = rig.actuators[0].plant.cylinder.stroke
    assert rig.with_options(amplitude=stroke / 2).demand.amplitude == stroke / 2
    with pytest.raises(ConfigError, match='demand.amplitude'):
        rig.with_options(amplitude=stroke / 2 * 1.01)
    with pytest.raises(ConfigError, match='demand.frequency'):     # --set goes through the same check
        rig.with_overrides({'demand.frequency': 1.2 * f_max})


def test_every_shipped_rig_still_loads():
    for name in available_rigs():
        load_rig(name)


# --- the condition monitor's gate (ehas_control.monitoring.gate) -------------------------------------------

def _cmd(vb, e):
    return VoltageCommand(voltage=vb, unsaturated=vb + 1.0, v_f0=0.0, v_fl=0.0, v_fbeta=0.0, v_b=vb, error=e,
                          p_pump_est=0.0, p_cap_est=0.0, p_rod_est=0.0)


def _feed(monitor, gated, cycles_fresh, cycles_stale, n=200):
    """A healthy periodic loop for ``cycles_fresh`` cycles, then the plant stops: the same measurement
    vector every tick while the demand goes on and the feedback winds up (what a stale sample gives)."""
    statuses = []
    measurement = None
    for k in range((cycles_fresh + cycles_stale) * n):
        phase = (k % n) / n
        fresh = k < cycles_fresh * n
        if fresh:
            measurement = (0.01 * math.sin(2 * math.pi * phase) + 1e-6 * k, 1e7 + k, 1e-4)
            cmd = _cmd(math.sin(2 * math.pi * phase), 1e-4)
        else:
            wind = (k - cycles_fresh * n) / n
            cmd = _cmd(math.sin(2 * math.pi * phase) + 2.0 * wind, 1e-3 * (1 + wind))
        if gated:
            monitor.sample(measurement)
        st = monitor.update(k * 1e-3, phase, cmd)
        if st is not None:
            statuses.append(st)
    return statuses


def test_gate_keeps_a_stopped_plant_out_of_the_scores():
    plain = _feed(ConditionMonitor(), False, 6, 4)
    assert max(s.level for s in plain) > OK            # what the realtime runs showed: a stale loop reads as a fault
    gate = GatedMonitor(ConditionMonitor(), stale_ticks=50)
    gated = _feed(gate, True, 6, 4)
    assert gate.closures == 1 and not gate.open
    assert all(s.level == OK for s in gated)
    fresh_only = _feed(ConditionMonitor(), False, 6, 0)
    # the gated monitor scored the fresh cycles exactly as a monitor fed only with them (but the last, whose
    # close would need the first stale tick)
    assert [(s.cycle, s.state, s.score) for s in gated] == [(s.cycle, s.state, s.score) for s in fresh_only]


def test_gate_passes_isolated_repeats_and_reopens():
    gate = GatedMonitor(ConditionMonitor(), stale_ticks=5)
    for k in range(100):
        gate.sample((float(k // 2),))           # every sample taken twice (io loop ahead of the plant)
        assert gate.open
    for _ in range(5):
        gate.sample((-1.0,))
    assert not gate.open and gate.closures == 1
    gate.sample((-2.0,))
    assert gate.open
    with pytest.raises(ValueError):
        GatedMonitor(ConditionMonitor(), stale_ticks=0)


def test_analysis_reads_the_rig_from_a_params_file_with_per_node_sections(tmp_path, monkeypatch):
    """The fallback for recordings without an embedded rig: the run's params.yaml, now one section per node."""
    from ehas_bringup.analysis import run as analysis
    from ehas_bringup.recording import mcap_reader
    from ehas_bringup.bringup import _node_specs, _write_params, effective_raw
    rig = load_rig('single_cylinder').with_options(controller='pi', frequency=2.0)
    _write_params(tmp_path / 'params.yaml', effective_raw(rig), _node_specs(rig, 'lockstep', 10, tmp_path / 'run.mcap'))
    assert '/**' not in (tmp_path / 'params.yaml').read_text()
    (tmp_path / 'run.mcap').write_bytes(b'')
    monkeypatch.setattr(mcap_reader, 'rig_description', lambda _p: None)
    got = analysis._rig_of_run(tmp_path / 'run.mcap')
    assert got.controller.type == 'pi' and got.demand.frequency == 2.0


def test_sim_threads_below_one_is_refused(capsys):
    code, err = _cli(capsys, 'sim', '--rig', 'bench_bank', '--cycles', '0.1', '--threads', '0')
    assert code == 2 and '--threads 0: must be at least 1' in err and 'Traceback' not in err


def test_the_bringups_duplicate_window_reaches_every_rig_node_and_a_bad_one_is_refused(tmp_path, monkeypatch):
    """``run_graph(duplicate_check_window=S)`` / ``EHAS_DUPLICATE_CHECK_WINDOW``: each rig node's params carry S
    (the recorder, which has no such parameter, none); unset, none is written (the node's 2 s); a value that is
    no number stops the run before anything starts, naming the variable."""
    from ehas_bringup import bringup
    rig = load_rig('serial_leg')
    specs = bringup._node_specs(rig, 'lockstep', 10, tmp_path / 'x.mcap', 0, duplicate_check_window=0.25)
    rig_nodes = [s for s in specs if s.name != 'recorder']
    assert {s.name for s in rig_nodes} >= {'plant', 'io_module', 'motion_planner', 'forward_kinematics',
                                           'valve_controller_lower', 'valve_controller_upper'}
    assert all(s.params['duplicate_check_window'] == 0.25 for s in rig_nodes)
    assert 'duplicate_check_window' not in next(s for s in specs if s.name == 'recorder').params
    assert all('duplicate_check_window' not in s.params
               for s in bringup._node_specs(rig, 'lockstep', 10, tmp_path / 'x.mcap', 0))
    monkeypatch.setenv(bringup.DUPLICATE_CHECK_ENV, 'soon')
    with pytest.raises(RigError, match="EHAS_DUPLICATE_CHECK_WINDOW='soon': not a number of seconds"):
        bringup.run_graph(rig, run_root=tmp_path, progress=False)


def test_the_run_window_is_the_loopback_profiles_only_where_the_nodes_get_that_profile(monkeypatch):
    """Unasked and unset, a run's rig nodes look LOCAL_DUPLICATE_CHECK_WINDOW for a twin where they get the run's
    loopback profile (one host, udp, LOCALHOST, no profile of the user's); elsewhere their own 2 s (None);
    asked or set, that value."""
    from ehas_bringup import bringup
    monkeypatch.delenv(bringup.DUPLICATE_CHECK_ENV, raising=False)
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = bringup._env(0)
    assert bringup.local_profile_applies(env, 'udp')
    assert not bringup.local_profile_applies(env, 'shm')
    assert bringup.twin_window(None, True) == bringup.LOCAL_DUPLICATE_CHECK_WINDOW
    assert bringup.twin_window(None, False) is None           # shm, two hosts, a profile of the user's
    assert bringup.twin_window(0.25, True) == 0.25
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    assert not bringup.local_profile_applies(bringup._env(0), 'udp')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/somewhere/profile.xml')
    assert not bringup.local_profile_applies(bringup._env(0), 'udp')
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    monkeypatch.setenv(bringup.DUPLICATE_CHECK_ENV, '0.5')
    assert bringup.twin_window(None, False) == 0.5

"""Rig descriptions: ``extends:`` variants state only what differs from their base (one description of a rig)."""
import pytest
from ehas_bringup.offline.simulator import simulate
from ehas_control.monitoring.monitor import ERROR, ConditionMonitor
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig, load_yaml, rig_path
from ehas_plant.rig.schema import flatten


def _write(path, text):
    path.write_text(text)
    return path


def test_model_variant_differs_from_its_base_only_where_it_says():
    base, model = load_rig('single_cylinder'), load_rig('single_cylinder_model')
    own = flatten({k: v for k, v in load_yaml(rig_path('single_cylinder_model')).items() if k != 'extends'})
    b, m = flatten(base.raw), flatten(model.raw)
    assert set(b) == set(m)
    changed = {k for k in b if b[k] != m[k]}
    assert changed and changed <= set(own)
    assert model.actuators[0].plant.friction_model == 'coulomb'
    assert model.actuators[0].effects.overlap_voltage == 0.0
    assert model.timing.plant_substep == 1e-5
    # everything the variant does not name comes from the base
    assert model.actuators[0].plant.valve == base.actuators[0].plant.valve
    assert model.actuators[0].models == base.actuators[0].models
    assert model.controller == base.controller


def test_extends_by_relative_path_and_override(tmp_path):
    _write(tmp_path / 'base.yaml', rig_path('single_cylinder').read_text())
    child = _write(tmp_path / 'child.yaml', 'extends: base.yaml\nname: child\ndemand: {frequency: 2.0}\n')
    rig = load_rig(str(child))
    assert rig.name == 'child'
    assert rig.demand.frequency == 2.0
    assert rig.demand.amplitude == load_rig('single_cylinder').demand.amplitude


def test_extends_cycle_and_bad_values_are_named(tmp_path):
    a = _write(tmp_path / 'a.yaml', 'extends: b.yaml\nname: a\n')
    _write(tmp_path / 'b.yaml', 'extends: a.yaml\nname: b\n')
    with pytest.raises(ConfigError, match='extends cycle'):
        load_rig(str(a))
    bad = _write(tmp_path / 'bad.yaml', 'extends: [single_cylinder]\nname: bad\n')
    with pytest.raises(ConfigError, match='extends must name a rig'):
        load_rig(str(bad))
    missing = _write(tmp_path / 'missing.yaml', 'extends: no_such_rig\nname: missing\n')
    with pytest.raises(ConfigError, match="unknown rig 'no_such_rig'"):
        load_rig(str(missing))
    _write(tmp_path / 'scalar.yaml', '3\n')
    _write(tmp_path / 'onscalar.yaml', 'extends: scalar.yaml\nname: x\n')
    with pytest.raises(ConfigError, match='must be a mapping'):
        load_rig(str(tmp_path / 'onscalar.yaml'))


@pytest.mark.parametrize('name, cause', [('single_cylinder_piston_wear', 'piston clearance'),
                                         ('single_cylinder_valve_wear', 'leakage growth')])
def test_shipped_wear_rigs_are_flagged_and_named(name, cause):
    """The demonstration rigs of the README: the monitor reaches ERROR after the fault with the right cause."""
    rig = load_rig(name)
    assert not rig.actuators[0].ageing.healthy
    statuses = simulate(rig, monitor=ConditionMonitor()).meta['condition']
    fault_cycle = int(rig.actuators[0].ageing.fault_time * rig.demand.frequency)
    assert all(s.level == 0 for s in statuses if s.cycle < fault_cycle)
    errors = [s for s in statuses if s.level == ERROR]
    assert errors and errors[0].cycle <= fault_cycle + 3
    assert cause in errors[0].likely_cause


def test_sim_command_reports_the_condition_trend(capsys):
    """`ehas sim --rig single_cylinder_valve_wear --json` carries the monitor's per-cycle verdicts."""
    import json

    from ehas_bringup.cli import main
    assert main(['sim', '--rig', 'single_cylinder_valve_wear', '--json']) == 0
    cond = json.loads(capsys.readouterr().out)['condition']
    assert cond['worst_level'] == 'ERROR'
    assert [c['cycle'] for c in cond['cycles']] == list(range(3, 8))
    assert cond['cycles'][0]['level'] == 'OK' and cond['cycles'][-1]['level'] == 'ERROR'


def test_set_overrides_merge_and_validate():
    """`--set KEY=VALUE`: dotted keys into the description, YAML values, validated like the file."""
    from ehas_bringup.cli import parse_overrides
    base = load_rig('single_cylinder')
    over = parse_overrides(['rig.ageing.fault_leakage_factor=10', 'rig.ageing.fault_time=4.0',
                            'controller.gains.kp=5e2'])
    assert over == {'rig.ageing.fault_leakage_factor': 10, 'rig.ageing.fault_time': 4.0, 'controller.gains.kp': 500.0}
    rig = base.with_overrides(over)
    assert rig.actuators[0].ageing.fault_leakage_factor == 10.0 and rig.actuators[0].ageing.fault_time == 4.0
    assert rig.controller.gains.kp == 500.0
    assert rig.raw['rig']['ageing']['fault_time'] == 4.0          # travels to the nodes with the description
    assert base.actuators[0].ageing.healthy                        # the base is untouched
    with pytest.raises(ConfigError, match='fault_leakage_factr'):
        base.with_overrides(parse_overrides(['rig.ageing.fault_leakage_factr=10']))
    with pytest.raises(ConfigError, match='must be a number'):
        base.with_overrides(parse_overrides(['controller.gains.kp=abc']))
    for bad in ('nonsense', '=3'):
        with pytest.raises(ConfigError, match='expected KEY=VALUE'):
            parse_overrides([bad])
    with pytest.raises(ConfigError, match='dotted key'):
        base.with_overrides({'rig..ageing': 1})


def test_test_verb_passes_every_argument_to_pytest(monkeypatch):
    """`ehas test -k NAME` (a leading option) reaches pytest with the suite; a named test file replaces it."""
    from ehas_bringup import cli
    calls = []
    monkeypatch.setattr(cli.subprocess, 'call', lambda cmd, cwd: calls.append(cmd) or 0)
    assert cli.main(['test', '-k', 'extends']) == 0
    assert calls[-1][-3:] == [str(cli.repo_root() / 'tests'), '-k', 'extends']
    assert cli.main(['test', 'tests/test_rig_config.py', '-x']) == 0
    assert str(cli.repo_root() / 'tests') not in calls[-1] and calls[-1][-2:] == ['tests/test_rig_config.py', '-x']


def test_options_survive_a_later_override_and_a_second_options_call():
    """with_options writes what it changes into the description, so a later with_overrides or with_options
    (both rebuild from it) keeps the law, gains, demand and pump chosen before (they were silently lost)."""
    r = load_rig('quadruped').with_options(controller='osffpid', plan='heave').with_options(frequency=0.2)
    assert (r.controller.type, r.plan.frequency) == ('osffpid', 0.2)
    assert r.with_overrides({'plan.settle_time': 2.0}).controller.type == 'osffpid'
    b = load_rig('single_cylinder').with_options(controller='cffpi', kp=500.0, frequency=0.5, pump_mode='fd')
    b2 = b.with_overrides({'demand.cycles': 1.0})
    assert (b2.controller.type, b2.controller.gains.kp, b2.demand.frequency, b2.demand.cycles, b2.pump_mode) == \
        ('cffpi', 500.0, 0.5, 1.0, 'fd')


def test_the_rig_file_names_its_default_arrangement():
    """Section ``graph``: the quadruped and the serial leg run composed-all unless --arrangement says otherwise
    (issues 10 and 8: twelve valves, and the leg's seven 1 kHz nodes, do not fit two cores as processes); the
    single cylinder keeps process-per-node; a bad value is refused by name. ``config show`` documents the key."""
    from ehas_bringup.bringup import ARRANGEMENTS, DEFAULT_ARRANGEMENT
    from ehas_plant.runtime.node_parameters import rig_key_meta
    assert load_rig('quadruped').graph.arrangement == load_rig('serial_leg').graph.arrangement == 'composed-all'
    assert load_rig('single_cylinder').graph.arrangement == DEFAULT_ARRANGEMENT == 'process-per-node'
    assert 'composed-all' in ARRANGEMENTS
    with pytest.raises(ConfigError, match="graph.arrangement"):
        load_rig('single_cylinder').with_overrides({'graph.arrangement': 'one-big-process'})
    assert 'arrangement' in rig_key_meta('graph.arrangement')['doc']


def test_a_run_directory_names_the_plan():
    """The run directory's label: the bench's frequency, a plan with its frequency, a walk by its name (a walk's
    directory said '0.1Hz', the heave's frequency it does not use)."""
    from ehas_bringup.bringup import run_label
    assert run_label(load_rig('single_cylinder').with_options(frequency=0.5)) == '0.5Hz'
    assert run_label(load_rig('serial_leg').with_options(plan='circle', frequency=0.2)) == 'circle_0.2Hz'
    assert run_label(load_rig('quadruped').with_options(plan='heave', frequency=0.2)) == 'heave_0.2Hz'
    assert run_label(load_rig('quadruped').with_options(plan='static_walk')) == 'static_walk'


def test_describing_every_key_of_a_rig_without_a_plan_imports_neither_plans_nor_numba():
    """The descriptors of a rig node's rig.* parameters (node_parameters.rig_key_meta) import a section's schema
    classes only for a key of that section: the plan settings live beside the plans, whose module imports the
    quadruped's kinematics and numba (0.5 s of every node's start when it was imported for any key). A fresh
    interpreter describes every key of the single cylinder (no plan) and of the serial leg (a plan)."""
    import subprocess
    import sys
    code = '''
import sys
from ehas_bringup.bringup import effective_raw
from ehas_plant.rig.description import load_rig
from ehas_plant.rig.schema import flatten
from ehas_plant.runtime.node_parameters import rig_key_meta
keys = list(flatten(effective_raw(load_rig('single_cylinder'))))
described = sum(rig_key_meta(k) is not None for k in keys)
print(len(keys), described, 'numba' in sys.modules, 'ehas_kinematics.plans.body' in sys.modules)
keys = [k for k in flatten(effective_raw(load_rig('serial_leg'))) if k.startswith('plan.')]
print(len(keys), sum(rig_key_meta(k) is not None for k in keys))
'''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120, check=True)
    first, second = out.stdout.split('\n')[:2]
    n_keys, described, numba, plans = first.split()
    assert int(described) > 0.9 * int(n_keys)           # the schema describes nearly every key
    assert (numba, plans) == ('False', 'False'), out.stdout
    n_plan, plan_described = map(int, second.split())
    assert n_plan > 0 and plan_described == n_plan      # the leg's plan keys are still described

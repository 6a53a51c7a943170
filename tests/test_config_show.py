"""``ehas config show`` (issue 12): the resolved rig description, commented, is a valid rig file that loads
back as the same rig; non-physical combinations are refused with the key named."""
import dataclasses

import pytest
import yaml
from ehas_bringup.cli import main
from ehas_bringup.config_show import resolved_description, show
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import available_rigs, load_rig, rig_from_dict

#: Rig fields the description determines (``raw``, ``source`` and the free text are bookkeeping)
_COMPARED = [f.name for f in dataclasses.fields(load_rig('single_cylinder')) if f.name not in
             ('raw', 'source', 'description')]


@pytest.mark.parametrize('name', available_rigs())
def test_show_loads_back_as_the_same_rig(name, tmp_path):
    rig = load_rig(name)
    text = show(rig)
    path = tmp_path / f'{name}_copy.yaml'
    path.write_text(text)
    again = load_rig(str(path))
    for field in _COMPARED:
        assert getattr(again, field) == getattr(rig, field), field
    assert 'extends' not in yaml.safe_load(text)


def test_show_applies_options_and_set(tmp_path):
    rig = load_rig('serial_leg').with_overrides({'plan.frequency': 0.2}, label='--set').with_options(
        controller='osffpid')
    desc = resolved_description(rig)
    assert desc['plan']['frequency'] == 0.2
    assert desc['controller']['type'] == 'osffpid'
    assert desc['controller']['gains'] == {'kp': 9.5, 'ki': 3.8, 'kd': 0.14}   # the law's thesis set (spec 3.5)
    again = rig_from_dict(desc, 'copy')
    assert again.plan == rig.plan and again.controller == rig.controller


def test_show_comments_units_ranges_and_defaults():
    text = show(load_rig('single_cylinder'))
    line = next(ln for ln in text.splitlines() if ln.strip().startswith('bulk_modulus:'))
    assert '[Pa]' in line and '> 0' in line and 'Table 3.1' in line
    # a schema default the file does not write is shown (timing.stiffness_step_limit is not in the file)
    assert 'stiffness_step_limit' not in load_rig('single_cylinder').raw['timing']
    assert any(ln.strip().startswith('stiffness_step_limit:') for ln in text.splitlines())


def test_cli_config_show(capsys):
    assert main(['config', 'show', '--rig', 'single_cylinder']) == 0
    out = capsys.readouterr().out
    assert out.startswith("# rig 'single_cylinder'")
    assert yaml.safe_load(out)['name'] == 'single_cylinder'
    assert main(['config', 'show', '--set', 'known.nosuch=1']) == 2
    assert "unknown key(s) ['nosuch']" in capsys.readouterr().err


def test_relief_below_cut_in_is_refused():
    with pytest.raises(ConfigError, match=r"'rig.effects.relief_pressure_vd' = 1e\+07 Pa must be above the pump's "
                                          r"cut-in pressure"):
        load_rig('single_cylinder').with_overrides({'rig.effects.relief_pressure_vd': 10e6}, label='--set')


def test_the_quadruped_plan_section_is_commented_from_its_own_schema():
    """The leg's and the quadruped's plan settings share keys (``type``, ``frequency``, ``cycles``) with other
    meanings: ``config show`` and the nodes' parameter descriptors take the rig's own plan class, and the
    quadruped-only keys are documented too (they had no comment)."""
    from ehas_kinematics.plans.body import QuadrupedPlanSettings
    from ehas_plant.runtime.node_parameters import rig_descriptor, rig_key_meta

    def plan_lines(name):
        """key -> line of the top-level ``plan`` section of ``config show``."""
        rows = show(load_rig(name)).split('\nplan:\n', 1)[1].splitlines()
        rows = rows[:next(i for i, ln in enumerate(rows) if not ln.startswith('  '))]
        return {ln.split(':')[0].strip(): ln for ln in rows}
    lines = plan_lines('quadruped')
    assert 'heave' in lines['type'].split('#', 1)[1] and 'vertical' not in lines['type']
    assert '#' in lines['static_walk_sway'] and 'spec 4.4' in lines['static_walk_sway']
    assert 'vertical' in plan_lines('serial_leg')['type']
    assert 'heave' in rig_key_meta('plan.type', QuadrupedPlanSettings)['doc']
    _value, desc = rig_descriptor('rig.plan.static_walk_sway', 0.0, True, QuadrupedPlanSettings)
    assert 'lateral body shift' in desc.description and 'rig key plan.static_walk_sway' in desc.description

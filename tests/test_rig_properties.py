"""Property-based checks of rig input (issue 12, hypothesis): any ``--set`` of a rig value is either refused
with a :class:`ConfigError` that names the key as written (the CLI's exit 2), or accepted and then a short
offline run ends with finite signals. Nothing in between: no traceback, no NaN, no hang.

The values drawn are of three kinds: near the rig's own value (x 0.3 .. 3, the plausible range a user
explores), anywhere (NaN, +-inf, 0, negatives, 1e+-30, wrong types), and unknown keys beside known ones.
Runs are 40 ticks from rest (``demand.cycles`` cut to 0.04 at 1 Hz), enough to step every part of the
loop once with the new value. ``derandomize``: CI draws the same examples every time.
"""
import math

import numpy as np
import pytest
from ehas_bringup.cli import main
from ehas_bringup.offline.simulator import simulate
from ehas_plant.errors import ConfigError, RigError
from ehas_plant.rig.description import load_rig
from ehas_plant.rig.schema import flatten
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

BASE = load_rig('single_cylinder')
#: every numeric value the bench's description writes, by its dotted key (the keys a user can --set)
NUMERIC = {k: v for k, v in flatten(BASE.raw).items()
           if isinstance(v, (int, float)) and not isinstance(v, bool) and not k.startswith('demand.')}
KEYS = sorted(NUMERIC)
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _short(rig):
    return rig.with_options(cycles=0.04)


def _accepted_or_named(assignments: dict):
    """The rig with ``assignments``, or None after checking the refusal names the (first) key as written."""
    try:
        rig = load_rig('single_cylinder').with_overrides(assignments, label='--set')
        event('accepted')
        return rig
    except ConfigError as exc:
        event('refused')
        text = str(exc)
        assert any(k in text for k in assignments), f'{assignments}: the error does not name the key: {text}'
        assert '--set ' in text
        return None


def _runs_finite(rig) -> None:
    try:
        run = simulate(_short(rig))
    except RigError as exc:       # a run refused before its first tick (e.g. the demand check) is a refusal too
        assert str(exc)
        return
    for name, col in run.columns.items():
        assert np.all(np.isfinite(col)), f'{name} not finite'


def test_the_keys_are_the_bench_values():
    assert len(KEYS) > 40 and 'known.bulk_modulus' in KEYS and 'rig.effects.spool_bandwidth' in KEYS


@SETTINGS
@given(key=st.sampled_from(KEYS), factor=st.floats(min_value=0.3, max_value=3.0))
def test_a_plausible_value_is_refused_by_name_or_runs_finite(key, factor):
    nominal = NUMERIC[key]
    value = type(nominal)(nominal * factor) if isinstance(nominal, float) else max(0, round(nominal * factor))
    rig = _accepted_or_named({key: value})
    if rig is not None:
        _runs_finite(rig)


_ANY = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0, 0.0, -1, -1e30, 1e30, 1e-30, True]),
                 st.text(max_size=5), st.lists(st.integers(), max_size=2), st.none())


@SETTINGS
@given(key=st.sampled_from(KEYS), value=_ANY)
def test_any_value_is_refused_by_name_or_runs_finite(key, value):
    rig = _accepted_or_named({key: value})
    if rig is not None:
        _runs_finite(rig)


@SETTINGS
@given(key=st.sampled_from(KEYS), suffix=st.from_regex(r'[a-z]{1,8}', fullmatch=True))
def test_an_unknown_key_beside_a_known_one_is_refused(key, suffix):
    section = key.rsplit('.', 1)[0]
    unknown = f'{section}.zz{suffix}'
    with pytest.raises(ConfigError) as err:
        load_rig('single_cylinder').with_overrides({unknown: 1.0}, label='--set')
    assert f'zz{suffix}' in str(err.value)


@pytest.mark.parametrize('item', ['known.cylinder.rod_diameter=0.05', 'demand.amplitude=0.2',
                                  'timing.plant_substep=0.00013', 'rig.effects.relief_pressure_vd=1e7',
                                  'known.bulk_modulus=.nan'])
def test_non_physical_combinations_exit_2_naming_the_key(capsys, item):
    assert main(['sim', '--cycles', '0.04', '--set', item]) == 2
    err = capsys.readouterr().err
    assert item.split('=')[0] in err and 'Traceback' not in err

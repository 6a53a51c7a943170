"""Re-identification of the condition set for condition monitoring (thesis sec. 4.6 step 2).

The condition decision set (c_vA, c_lA, c_lc, F_c, sigma_v over :class:`ConditionBounds` [A]),
true values under an ageing profile, and the changes between a baseline and a later
identification against :class:`ConditionThresholds` with the thesis' readings
(:data:`CONDITION_READINGS`; sec. 4.3/4.6).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ehas_plant.rig.params import HydraulicModel

from .decision import DecisionParameter
from .problem import IdentificationProblem
from .rcga import IdentificationResult
from .validation import bound_hits, decision_values


@dataclass(frozen=True)
class ConditionBounds:
    """Search ranges of the condition decision set (:func:`condition_parameters`), all [A].

    The thesis (sec. 4.3/4.6; spec manipulators 3.7 step 2) proposes re-running the
    identification to re-estimate c_v, c_lA/c_lB, c_lc, F_c and alpha_v, but gives no bounds.
    The ranges must hold the healthy value *and* the faults to be read (a fault outside
    them would be reported at the bound, not estimated). Why each range
    (docs/identification.md, "Re-identification for condition monitoring"):

    * ``valve_factor`` x the base model's c_vA (c_vB tied, 2:1, A6): the catalogue value
      (Table 3.1) can be wrong either way, wear only lowers the metering gain; 0.3 holds
      the 0.7 fault with room for the full rig's overlap, which the model can only absorb
      as a lower gain, 1.5 a catalogue that understates the valve;
    * ``leakage_factor`` x the base model's c_lA (c_lB tied, 2:1, A6): 0.2 for a new valve
      tighter than its catalogue; 30 = three times the x10 wear the condition monitor is
      calibrated on (docs/assumptions.md), so that fault lies inside the range;
    * ``piston_leakage`` c_lc [m^3/(s Pa)]: 0 (Ch. 2/3's healthy piston, and a laminar
      leak cannot be negative) to 2e-10, twice the largest piston-clearance fault the
      monitor was measured on (1e-10; 3e-11 is the demo rig's);
    * ``coulomb`` F_c [N]: Table 3.3's [45, 60] is the healthy bench's range; 20-400 N
      spans 0.4x-7.5x its mean 53.1 N, holding a x5 friction fault (5 x 56 = 280 N);
    * ``viscous`` sigma_v (alpha_v) [N s/m]: Table 3.3's [400, 550] widened to
      200-2000 (0.43x-4.3x its mean 461.6): a clogged clearance raises the viscous term
      as the seals raise F_c.
    """

    valve_factor: tuple[float, float] = (0.3, 1.5)
    leakage_factor: tuple[float, float] = (0.2, 30.0)
    piston_leakage: tuple[float, float] = (0.0, 2.0e-10)
    coulomb: tuple[float, float] = (20.0, 400.0)
    viscous: tuple[float, float] = (200.0, 2000.0)

    def __post_init__(self) -> None:
        for name in ('valve_factor', 'leakage_factor', 'piston_leakage', 'coulomb', 'viscous'):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
                raise ValueError(f'condition bound {name} = ({lo!r}, {hi!r}) must satisfy 0 <= lower < upper')
        if self.valve_factor[0] <= 0.0:
            raise ValueError('condition bound valve_factor: the lower bound must be positive (c_v > 0)')


#: the documented condition bounds [A] (see :class:`ConditionBounds`).
CONDITION_BOUNDS = ConditionBounds()

#: per condition parameter: the direction a wear change takes (+1 rises, -1 falls) and the thesis' reading
#: of such a change (sec. 4.3/4.6; spec manipulators 3.7 step 3). c_v is re-estimated by the thesis but
#: given no reading; "valve gain loss" is the ageing model's [A] (ehas_plant.physics.ageing: worn metering).
CONDITION_READINGS: dict[str, tuple[int, str]] = {
    'c_vA': (-1, 'valve gain loss: worn metering edges (c_vA, c_vB down) [A]'),
    'c_lA': (+1, 'valve wear: leakage across the metering lands (c_lA, c_lB up)'),
    'c_lc': (+1, 'piston clearance: cross-port flow past the piston (c_lc up)'),
    'Fc': (+1, 'seal degradation or clogged clearance (F_c up)'),
    'sigma_v': (+1, 'seal degradation or clogged clearance (alpha_v up)'),
    'F_m': (+1, 'seal degradation or clogged clearance (friction F_c + alpha_v v_m up)'),
}


def condition_parameters(base_model: HydraulicModel, bounds: ConditionBounds = CONDITION_BOUNDS
                         ) -> tuple[DecisionParameter, ...]:
    """The condition decision set of the OSFF identification model (thesis sec. 4.6 step 2), in the thesis'
    order c_v, c_l, c_lc, F_c, alpha_v:

    * ``c_vA`` valve coefficient of port A (2.4c-f), c_vB tied at the base model's ratio;
    * ``c_lA`` orifice leakage coefficient of port A (2.3c,d), c_lB tied at the base model's ratio;
    * ``c_lc`` laminar piston leakage q_lc = c_lc (P_c - P_r) (4.7j,k; kernel (2.4a,b));
    * ``Fc`` Coulomb friction and ``sigma_v`` viscous friction (2.2b).

    Bounds: :class:`ConditionBounds` (c_vA, c_lA relative to ``base_model``'s values, the rest absolute).
    Every other parameter keeps ``base_model``'s value (a baseline identification or the catalogue).
    No thesis values: ``thesis_mean`` etc. are NaN.
    """
    if base_model.leakage_model != 'orifice':
        raise ValueError(f'the condition set identifies the orifice leakage c_lA (2.3c,d) of the OSFF model; '
                         f'the base model has {base_model.leakage_model!r} leakage')
    v = base_model.valve
    if not (v.valve_coefficient_a > 0.0 and v.leakage_coefficient_a > 0.0):
        raise ValueError('the base model needs positive c_vA and c_lA (the condition bounds are relative to them)')
    nan = math.nan
    b = bounds
    cva, cla = v.valve_coefficient_a, v.leakage_coefficient_a
    return (
        DecisionParameter('c_vA', 'valve.valve_coefficient_a', b.valve_factor[0] * cva, b.valve_factor[1] * cva,
                          'm^3/(s V Pa^0.5)', '1e-8 m^3/(s V Pa^0.5)', 1e-8, nan, nan, nan,
                          tied=('valve.valve_coefficient_b',)),
        DecisionParameter('c_lA', 'valve.leakage_coefficient_a', b.leakage_factor[0] * cla,
                          b.leakage_factor[1] * cla, 'm^3/(s Pa^0.5)', '1e-9 m^3/(s Pa^0.5)', 1e-9, nan, nan, nan,
                          tied=('valve.leakage_coefficient_b',)),
        DecisionParameter('c_lc', 'cylinder.piston_leakage_coefficient', b.piston_leakage[0], b.piston_leakage[1],
                          'm^3/(s Pa)', '1e-12 m^3/(s Pa)', 1e-12, nan, nan, nan),
        DecisionParameter('Fc', 'friction.coulomb', b.coulomb[0], b.coulomb[1], 'N', 'N', 1.0, nan, nan, nan),
        DecisionParameter('sigma_v', 'friction.viscous', b.viscous[0], b.viscous[1], 'N s/m', 'N s/m', 1.0,
                          nan, nan, nan),
    )


def condition_problem(problem: IdentificationProblem, base_model: HydraulicModel,
                      bounds: ConditionBounds = CONDITION_BOUNDS) -> IdentificationProblem:
    """The recording of ``problem`` with the condition decision set (:func:`condition_parameters`) on
    ``base_model`` (its other values fixed): kind ``'condition'``."""
    return replace(problem, kind='condition', base_model=base_model,
                   parameters=condition_parameters(base_model, bounds))


def aged_model(model: HydraulicModel, profile, t: float) -> HydraulicModel:
    """``model`` aged by an :class:`~ehas_plant.physics.ageing.AgeingProfile` at run time ``t`` [s]: the values
    ``ehas_plant.physics.ageing.apply_ageing`` writes into the plant (c_lA, c_lB, F_c, F_s, c_vA, c_vB by the
    factors, c_lc by absolute terms)."""
    from ehas_plant.physics.ageing import aged_piston_leakage, ageing_factors
    lk, fr, cv = ageing_factors(profile, t)
    cv = max(cv, 1e-12)
    v, f, c = model.valve, model.friction, model.cylinder
    return replace(model,
                   valve=replace(v, leakage_coefficient_a=v.leakage_coefficient_a * lk,
                                 leakage_coefficient_b=v.leakage_coefficient_b * lk,
                                 valve_coefficient_a=v.valve_coefficient_a * cv,
                                 valve_coefficient_b=v.valve_coefficient_b * cv),
                   friction=replace(f, coulomb=f.coulomb * fr, static=f.static * fr),
                   cylinder=replace(c, piston_leakage_coefficient=aged_piston_leakage(
                       profile, c.piston_leakage_coefficient, t)))


def aged_decision_values(parameters: Sequence[DecisionParameter], model: HydraulicModel, profile,
                         duration: float) -> np.ndarray:
    """The rig's true values of ``parameters`` under its ageing ``profile`` over a recording of ``duration`` [s]
    (:func:`decision_values` of :func:`aged_model`); NaN where the value changes within the recording (a
    drift, or a step inside it) or the structure lacks the parameter."""
    times = [0.0, float(duration)]
    if 0.0 < profile.fault_time < duration:
        times.append(float(profile.fault_time))
    vals = np.array([decision_values(parameters, aged_model(model, profile, t)) for t in times])
    out = vals[0].copy()
    out[~np.all(vals == vals[0], axis=0)] = math.nan
    return out


@dataclass(frozen=True)
class ConditionThresholds:
    """When a re-identified change is read (:func:`condition_changes`), all [A]:

    * ``significance`` = 2: the change of the mean must exceed this many SDs of the runs of *either*
      identification (population SD, 3.12g). The runs' SD measures how well the optimiser pins the value on
      one recording (DE runs on the model rig agree to < 0.1 %), not how much it moves between recordings, so it is
      necessary but not sufficient;
    * ``min_relative`` = 0.10: and |aged / baseline - 1| >= 10 %, the order of the thesis' own spread of
      identified values (Tables 3.2/3.3: SD 0.3-15 % of the means, most 3-8 %);
    * ``min_piston_leakage`` = 3e-12 m^3/(s Pa): for c_lc, whose healthy value is 0 (a relative change says
      nothing), an absolute change of at least the step the condition monitor does not flag (c_lc +3e-12:
      score 0.04 < 0.05, docs/assumptions.md).
    """

    significance: float = 2.0
    min_relative: float = 0.10
    min_piston_leakage: float = 3.0e-12

    def __post_init__(self) -> None:
        if not (self.significance > 0.0 and self.min_relative >= 0.0 and self.min_piston_leakage >= 0.0):
            raise ValueError('condition thresholds: significance > 0, min_relative >= 0, min_piston_leakage >= 0')


#: the documented thresholds [A] (see :class:`ConditionThresholds`).
CONDITION_THRESHOLDS = ConditionThresholds()


def friction_speed(problem: IdentificationProblem) -> float:
    """v_m = mean(v^2) / mean(|v|) of the recorded motion [m/s] (v = dy/dt by differences of the recorded y).

    The friction (2.2b) dissipates F_c mean|v| + sigma_v mean(v^2) = F_m mean|v| over the recording, so
    F_m = F_c + sigma_v v_m is the mean friction force the recording weighs: one PI run fixes F_m well,
    but not its split into F_c and sigma_v (a flat valley of Is, docs/identification.md).
    """
    v = np.diff(problem.y_measured) / problem.dt
    speed = float(np.mean(np.abs(v)))
    if not speed > 0.0:
        raise ValueError('the recording does not move: no friction speed')
    return float(np.mean(v * v)) / speed


def condition_changes(baseline: IdentificationResult, aged: IdentificationResult, *,
                      thresholds: ConditionThresholds = CONDITION_THRESHOLDS, v_m: float | None = None,
                      true_baseline: Sequence[float] | None = None,
                      true_aged: Sequence[float] | None = None) -> dict[str, dict[str, Any]]:
    """Per parameter the change of the mean (3.12f) from a baseline to a later identification of the same
    decision set, whether it exceeds the runs' spread, and the thesis' reading (:data:`CONDITION_READINGS`).

    * ``change`` = aged mean - baseline mean (SI); ``rel_change`` = aged / baseline - 1, None when zero is
      inside the bounds and the baseline mean lies within 1 % of the bound range of it (c_lc of a healthy
      piston; a mean at a positive lower bound keeps its relative change);
    * ``change_in_sd`` = |change| / max(SD_baseline, SD_aged) (population SDs over the runs, 3.12g);
      ``exceeds_spread``: > ``thresholds.significance``; ``significant``: that, and the change is at least
      ``min_relative`` (from a ~0 baseline: ``min_piston_leakage`` for c_lc, ``min_relative`` of the bound
      range for any other parameter) (:class:`ConditionThresholds`);
    * ``reading``: for a significant change in the parameter's wear direction the thesis' reading;
      against it 'opposite to wear (no thesis reading)'; else None;
    * ``baseline_at_bound`` / ``aged_at_bound``: the bound (:func:`bound_hits`) a mean sits at (the bound,
      not the recording, set it: a change to or from a bound is a lower limit of the change);
    * ``v_m`` given (:func:`friction_speed` [m/s]): a derived row ``F_m`` = F_c + sigma_v v_m
      per run, which carries the friction reading (F_c or alpha_v up); F_c and sigma_v are then listed
      but not read on their own (their split is not identified by one run);
    * ``true_*``: the rig's values and their change when given (NaN entries: None).
    """
    if baseline.names != aged.names or not (np.array_equal(baseline.lower, aged.lower)
                                            and np.array_equal(baseline.upper, aged.upper)):
        raise ValueError('baseline and aged identifications must use the same decision set and bounds')
    th = thresholds
    tb = None if true_baseline is None else np.asarray(true_baseline, dtype=np.float64)
    ta = None if true_aged is None else np.asarray(true_aged, dtype=np.float64)
    names = list(baseline.names)
    rows = [(prm.name, prm.lower, prm.upper, baseline.estimates[:, i], aged.estimates[:, i],
             None if tb is None else tb[i], None if ta is None else ta[i])
            for i, prm in enumerate(baseline.parameters)]
    derived = v_m is not None and 'Fc' in names and 'sigma_v' in names
    if derived:
        vm = float(v_m)
        ic, iv = names.index('Fc'), names.index('sigma_v')

        def fm(x: Any) -> Any:
            return x[..., ic] + vm * x[..., iv]
        lo, hi = baseline.lower, baseline.upper
        rows.append(('F_m', float(fm(lo)), float(fm(hi)), fm(baseline.estimates), fm(aged.estimates),
                     None if tb is None else float(fm(tb)), None if ta is None else float(fm(ta))))

    def opt(x: Any) -> float | None:
        return float(x) if x is not None and math.isfinite(float(x)) else None

    out: dict[str, dict[str, Any]] = {}
    for name, lower, upper, eb, ea, t0, t1 in rows:
        span = upper - lower
        mb, ma = float(np.mean(eb)), float(np.mean(ea))
        sb, sa = float(np.std(eb)), float(np.std(ea))
        d = ma - mb
        near_zero = lower <= 0.0 <= upper and abs(mb) <= 0.01 * span
        rel = None if near_zero else ma / mb - 1.0
        floor = th.min_piston_leakage if name == 'c_lc' else th.min_relative * span
        spread = max(sb, sa)
        in_sd = abs(d) / spread if spread > 0.0 else (math.inf if d != 0.0 else 0.0)
        exceeds = bool(in_sd > th.significance)
        large = (abs(d) >= floor) if near_zero else (abs(rel) >= th.min_relative)
        sig = exceeds and bool(large)
        sign, text = CONDITION_READINGS.get(name, (0, ''))
        read_alone = not (derived and name in ('Fc', 'sigma_v'))
        reading = None
        if sig and sign and read_alone:
            reading = text if d * sign > 0.0 else 'opposite to wear (no thesis reading)'
        at = (None, None) if name == 'F_m' else (bound_hits([mb], [lower], [upper])[0],
                                                 bound_hits([ma], [lower], [upper])[0])
        entry: dict[str, Any] = {
            'baseline_mean': mb, 'baseline_sd': sb, 'aged_mean': ma, 'aged_sd': sa, 'change': d,
            'rel_change': rel, 'change_in_range': d / span, 'change_in_sd': opt(in_sd),
            'exceeds_spread': exceeds, 'significant': sig,
            'direction': 'up' if d > 0 else 'down' if d < 0 else '', 'reading': reading,
            'read': read_alone, 'baseline_at_bound': at[0], 'aged_at_bound': at[1], 'lower': lower, 'upper': upper}
        if name == 'F_m':
            entry['friction_speed'] = vm
        if tb is not None and ta is not None:
            u0, u1 = opt(t0), opt(t1)
            entry.update(true_baseline=u0, true_aged=u1, true_change=None if u0 is None or u1 is None else u1 - u0,
                         true_rel_change=None if u0 is None or u1 is None or u0 == 0.0 else u1 / u0 - 1.0)
        out[name] = entry
    return out


def condition_findings(changes: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The thesis' readings of the significant wear-direction changes, one line per parameter."""
    return [f"{name}: {c['reading']}" for name, c in changes.items()
            if c['reading'] and not c['reading'].startswith('opposite')]


def format_condition_table(result: IdentificationResult, changes: Mapping[str, Mapping[str, Any]],
                           thresholds: ConditionThresholds = CONDITION_THRESHOLDS) -> str:
    """Text table of :func:`condition_changes` in printed units (``table_scale``), with the readings."""
    has_true = any('true_aged' in c for c in changes.values())
    units = {p.name: (p.table_unit, p.table_scale) for p in result.parameters}
    units['F_m'] = ('N', 1.0)
    head = (f"  {'parameter':30s}{'baseline':>10s}{'SD':>9s}{'aged':>10s}{'SD':>9s}{'change %':>10s}"
            f"{'|chg|/SD':>10s}  {'signif.':8s}")
    if has_true:
        head += f"{'true base':>10s}{'true aged':>10s}{'true chg %':>11s}"
    lines = [f're-identification, condition set (mean over the runs; significant: |change| > '
             f'{thresholds.significance:g} SD of either and >= {100 * thresholds.min_relative:g} % '
             f'(c_lc: >= {thresholds.min_piston_leakage:.3g} m^3/(s Pa)))', head]

    def pct(x: float | None) -> str:
        return 'n/a' if x is None else f'{100 * x:+.1f}'

    def val(x: float | None, sc: float) -> str:
        return 'n/a' if x is None else f'{x / sc:.4g}'

    for name, c in changes.items():
        tu, sc = units[name]
        sd = c['change_in_sd']
        flag = 'yes' if c['significant'] else ('spread' if c['exceeds_spread'] else 'no')
        flags = ''.join(f" ({w} at {b})" for w, b in (('baseline', c['baseline_at_bound']),
                                                      ('aged', c['aged_at_bound'])) if b)
        label = name + ' [' + tu + ']'
        line = (f"  {label:30s}{c['baseline_mean'] / sc:10.4g}{c['baseline_sd'] / sc:9.3g}"
                f"{c['aged_mean'] / sc:10.4g}{c['aged_sd'] / sc:9.3g}{pct(c['rel_change']):>10s}"
                f"{'inf' if sd is None else f'{sd:.1f}':>10s}  {flag:8s}")
        if has_true:
            line += (f"{val(c.get('true_baseline'), sc):>10s}{val(c.get('true_aged'), sc):>10s}"
                     f"{pct(c.get('true_rel_change')):>11s}")
        if not c['read']:
            flags += ' (read via F_m)'
        lines.append(line + flags)
        if c['rel_change'] is None:
            lines.append(f"  {'':30s}change {c['change'] / sc:+.4g} {tu} "
                         f"({100 * c['change_in_range']:+.1f} % of the bound range; baseline ~0)")
        if name == 'F_m':
            lines.append(f"  {'':30s}F_m = Fc + sigma_v v_m, v_m = {c['friction_speed']:.4g} m/s "
                         f"(mean(v^2)/mean|v| of the baseline recording)")
    found = condition_findings(changes)
    lines.append('reading (thesis sec. 4.6): ' + ('; '.join(found) if found else
                                                  'no significant change in a wear direction'))
    against = [n for n, c in changes.items() if c['reading'] and c['reading'].startswith('opposite')]
    if against:
        lines.append('  significant against the wear direction: ' + ', '.join(against))
    return '\n'.join(lines)

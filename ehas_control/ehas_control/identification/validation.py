"""Held-out prediction and bias of an identified model (Is (3.12d), IAE (3.17a), mean/SD (3.12f,g)).

:func:`predict` replays a recording's voltage open loop into a model; :func:`reference_models`
gives the models it is compared with; :func:`bias_report` the bias of the means from a
rig's true values and the bounds they sit at (:func:`bound_hits`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ehas_plant.rig.params import HydraulicModel

from .decision import DecisionParameter
from .problem import IdentificationProblem
from .rcga import IdentificationResult


def decision_values(parameters: Sequence[DecisionParameter], model: HydraulicModel) -> np.ndarray:
    """The values of ``parameters`` in ``model`` (SI); NaN where the model's structure lacks the parameter.

    A Stribeck field (F_s, v_s) is undefined in a Coulomb model (2.2b), a bell-leakage
    field (Q_l0, Q_l1, a_l) in an orifice-leakage model (2.3c,d): e.g. the CFF bell
    parameters have no true value on a rig whose leakage is an orifice.
    """
    out = np.empty(len(parameters))
    for i, prm in enumerate(parameters):
        obj: Any = model
        for part in prm.path.split('.'):
            obj = getattr(obj, part)
        out[i] = float(obj)
        if prm.path in ('friction.static', 'friction.stribeck_velocity') and model.friction_model != 'stribeck':
            out[i] = math.nan
        if prm.path.startswith('valve.bell_leak_') and model.leakage_model != 'bell':
            out[i] = math.nan
    return out


def bound_hits(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, fraction: float = 0.01) -> list[str | None]:
    """Per parameter 'lower' / 'upper' if ``x`` lies within ``fraction`` of the bound range (p_u - p_l) of
    that bound, else None. Applied to the mean over runs: a mean at a bound says every run ran into it,
    i.e. the bound, not the recording, set the estimate."""
    x = np.asarray(x, dtype=np.float64)
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    margin = fraction * (upper - lower)
    return ['lower' if xi <= lo + m else 'upper' if xi >= hi - m else None
            for xi, lo, hi, m in zip(x, lower, upper, margin)]


def bias_report(result: IdentificationResult, true: np.ndarray, fraction: float = 0.01) -> dict[str, dict[str, Any]]:
    """Per parameter: bias of the mean over the runs (3.12f) from the rig's true value (SI and relative),
    the bias in SDs of the runs (3.12g, population SD), the bound the mean sits at (:func:`bound_hits`),
    and the share of runs whose best vector sits at a bound. ``true`` NaN (parameter not in the rig's
    structure, :func:`decision_values`): bias None."""
    true = np.asarray(true, dtype=np.float64)
    mean, sd = result.mean, result.sd
    at = bound_hits(mean, result.lower, result.upper, fraction)
    per_run = np.array([bound_hits(e, result.lower, result.upper, fraction) for e in result.estimates],
                       dtype=object)
    out: dict[str, dict[str, Any]] = {}
    for i, prm in enumerate(result.parameters):
        t = float(true[i])
        has = math.isfinite(t)
        bias = float(mean[i] - t) if has else None
        out[prm.name] = {
            'true': t if has else None,
            'bias': bias,
            'rel_bias': float(mean[i] / t - 1.0) if has and t != 0.0 else None,
            'bias_in_sd': float(bias / sd[i]) if bias is not None and sd[i] > 0.0 else None,
            'bias_in_range': float(bias / (prm.upper - prm.lower)) if bias is not None else None,
            'at_bound': at[i],
            'runs_at_bound': float(np.mean([h is not None for h in per_run[:, i]])),
        }
    return out


def format_bias_table(result: IdentificationResult, report: Mapping[str, Mapping[str, Any]]) -> str:
    """Text table of :func:`bias_report` in the thesis' printed units (Tables 3.2/3.3)."""
    lines = ['bias vs rig true value (mean over the runs - true; at bound: mean within 1 % of the bound range)',
             f"  {'parameter':18s}{'mean':>10s}{'true':>10s}{'bias':>10s}{'bias %':>9s}{'bias/SD':>9s}  "
             f"{'at bound':10s}runs at a bound"]
    for prm, m in zip(result.parameters, result.mean):
        r = report[prm.name]
        sc = prm.table_scale
        head = f'  {prm.name + " [" + prm.table_unit + "]":18s}{m / sc:10.4g}'
        if r['true'] is None:
            lines.append(head + f"{'n/a':>10s}{'':>10s}{'':>9s}{'':>9s}  {r['at_bound'] or '-':10s}"
                         f"{100 * r['runs_at_bound']:.0f} %   (not in the rig's structure)")
            continue
        rel = '' if r['rel_bias'] is None else f"{100 * r['rel_bias']:+.1f}"
        bsd = '' if r['bias_in_sd'] is None else f"{r['bias_in_sd']:+.1f}"
        lines.append(head + f"{r['true'] / sc:10.4g}{r['bias'] / sc:+10.3g}{rel:>9s}{bsd:>9s}  "
                            f"{r['at_bound'] or '-':10s}{100 * r['runs_at_bound']:.0f} %")
    hit = [p.name for p in result.parameters if report[p.name]['at_bound']]
    if hit:
        lines.append('  at their bounds: ' + ', '.join(f"{n} ({report[n]['at_bound']})" for n in hit)
                     + ' -- the bound, not the recording, fixes these; they absorb what the model lacks')
    return '\n'.join(lines)


@dataclass(frozen=True)
class Prediction:
    """Open-loop prediction of a recording by one model (prediction vs recorded y).

    Is (3.12d) [m s]; IAE (3.17a) of the prediction error, ``int |y_model - y| dt / (a n T)``
    with the recording's demand amplitude a (the normalisation of ``ehas_bringup.analysis.indices``);
    max and RMS error [m]; ``y`` the predicted position per tick [m].
    """

    Is: float
    IAE: float
    max_abs_error: float
    rms_error: float
    y: np.ndarray

    def as_dict(self) -> dict[str, float]:
        return {'Is_m_s': self.Is, 'IAE': self.IAE, 'max_abs_error_m': self.max_abs_error,
                'rms_error_m': self.rms_error}


def predict(problem: IdentificationProblem, model: HydraulicModel | Sequence[float], amplitude: float) -> Prediction:
    """Replay the recording's voltage open loop into ``model`` (a HydraulicModel, or a decision vector of
    ``problem``) from rest, and score the predicted y against the recorded y: Is (3.12d), IAE (3.17a).
    A prediction that goes non-finite scores inf."""
    if not amplitude > 0.0:
        raise ValueError(f'amplitude = {amplitude!r} m must be positive (IAE (3.17a) divides by it)')
    sim = problem.simulate(model)
    Is = float(sim['Is'])
    if not math.isfinite(Is):
        return Prediction(math.inf, math.inf, math.inf, math.inf, sim['y'])
    e = sim['y'] - problem.y_measured
    iae = problem.dt * float(np.sum(np.abs(e))) / (amplitude * problem.duration)          # (3.17a)
    return Prediction(Is, iae, float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e))), sim['y'])


def prediction_labels(kind: str) -> dict[str, str]:
    """Printed names of the models a prediction compares (keys of :func:`reference_models` and the
    identified ``identified_mean`` / ``identified_best``)."""
    table = {'osff': 'Table 3.3', 'cff': 'Table 3.2'}.get(kind, 'rig file')
    return {'identified_mean': 'identified (mean of runs)', 'identified_best': 'identified (best run)',
            'catalogue': f'catalogue ({table} means)', 'true_in_model': 'rig true values, model structure',
            'rig_plant': 'rig plant, own laws, no spool/overlap'}


def reference_models(problem: IdentificationProblem, catalogue: HydraulicModel,
                     plant: HydraulicModel) -> tuple[dict[str, HydraulicModel], dict[str, str]]:
    """The reference models a prediction is compared with, and why one is missing.

    * ``catalogue``: the controllers' model of this kind (the rig file's Table 3.2/3.3 means);
    * ``true_in_model``: the identification model (``problem.base_model``'s structure and
      known values) with the rig's true decision values -- missing when the rig's structure
      lacks a decision parameter (:func:`decision_values`), e.g. CFF bell leakage on an
      orifice-leakage rig;
    * ``rig_plant``: the rig's true HydraulicModel in its own structure (e.g. Stribeck
      friction) -- what remains of its prediction error is the rig effects the kernel does
      not simulate (spool lag, overlap, sensor noise, stiff end stops, relief valve).
    """
    models = {'catalogue': catalogue, 'rig_plant': plant}
    missing: dict[str, str] = {}
    true = decision_values(problem.parameters, plant)
    if np.all(np.isfinite(true)):
        models['true_in_model'] = problem.model_for(true)
    else:
        missing['true_in_model'] = 'the rig has no ' + ', '.join(
            n for n, t in zip(problem.names, true) if not math.isfinite(t))
    order = ('catalogue', 'true_in_model', 'rig_plant')
    return {k: models[k] for k in order if k in models}, missing


def validate(models: Mapping[str, HydraulicModel | Sequence[float]], problem: IdentificationProblem,
             amplitude: float) -> dict[str, Prediction]:
    """:func:`predict` of every model (label -> HydraulicModel or decision vector) on one recording."""
    return {label: predict(problem, m, amplitude) for label, m in models.items()}


def format_predictions(recordings: Sequence[tuple[str, IdentificationProblem, Mapping[str, Prediction]]],
                       labels: Mapping[str, str] | None = None) -> str:
    """Text table: per recording (title, problem, label -> Prediction) Is, IAE, max |e|, the floor."""
    labels = dict(labels or {})
    lines = []
    for title, prob, preds in recordings:
        lines.append(f'{title}: {len(prob.voltage)} ticks ({prob.duration:g} s), quantisation floor of Is '
                     f'{prob.quantisation_floor:.3g} m s')
        w = max(len(labels.get(k, k)) for k in preds) + 2
        lines.append(f"    {'model':{w}s}{'Is [m s]':>11s}{'IAE':>10s}{'max |e| [mm]':>14s}{'rms [mm]':>10s}")
        for k, p in preds.items():
            lines.append(f'    {labels.get(k, k):{w}s}{p.Is:11.4g}{p.IAE:10.4g}{1e3 * p.max_abs_error:14.4g}'
                         f'{1e3 * p.rms_error:10.4g}')
    return '\n'.join(lines)

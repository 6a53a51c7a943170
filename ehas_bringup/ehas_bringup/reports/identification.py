"""What ``ehas identify`` reports: the results dict and the text of an identification (thesis sec. 3.5).

:func:`fit_report` is the RCGA mean/SD table (3.12f,g) or the DE best vector with the bias vs the rig's
true values; :func:`validation_report` (``--validate``) the open-loop prediction (Is (3.12d), IAE (3.17a))
of the identification recording and of held-out recordings; :func:`condition_report` (``--condition``)
the re-identification of the condition set (thesis sec. 4.6 step 2). Each returns the JSON-ready dict
and the text lines; ``cmd_identify`` in :mod:`ehas_bringup.cli` prints them.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from ehas_control import identification as idn
from ehas_plant.errors import ConfigError

from ..analysis import run as analysis


def run_label(mcap: str | Path) -> str:
    """A recording's short name: its run directory for ``RUN/run.mcap``, else the file's stem."""
    p = Path(mcap).resolve()
    return p.parent.name if p.name == 'run.mcap' else p.stem


def beside(mcap: str | Path, name: str) -> Path:
    """Output file next to a recording: ``RUN/name`` for ``RUN/run.mcap``, else ``DIR/<stem>_name``
    (several recordings in one directory keep their own plots)."""
    p = Path(mcap).resolve()
    return p.parent / (name if p.name == 'run.mcap' else f'{p.stem}_{name}')


def num(x: Any) -> Any:            # JSON has no NaN/inf: None
    return float(x) if x is not None and math.isfinite(float(x)) else None


#: default number of RCGA runs on a leg recording: one leg candidate replays two actuators over the plan
#: (4000 ticks each at 0.5 Hz x 2 cycles, a Newton solve per tick), ~6-8 ms of one core under load, so 10 runs
#: (~4000 simulations) take ~30 s on this machine where the bench's 50 take about as long (docs/identification.md)
LEG_DEFAULT_RUNS = 10


def is_leg(rig: Any) -> bool:
    """A recording of the serial leg (mechanism ``leg_links``): identified by :mod:`...leg_problem`."""
    return getattr(rig, 'mechanism_type', None) == 'leg_links'


def problem_of(path: str, model: str, *, leg: dict[str, Any] | None = None):
    """The rig of a recording and its identification problem (at most 3 cycles scored). A leg recording
    gives the leg's friction problem (:func:`leg_problem_from_run`, options ``leg``) when ``leg`` is given,
    else a ConfigError (the bench's models and verbs do not apply to it)."""
    run, _raw = analysis.load_run(path)
    rig = run.rig
    try:
        if is_leg(rig):
            if leg is None:
                raise ValueError(f'rig {rig.name!r} is a serial leg: its identification is the friction '
                                 f'(F_c, alpha_v) of `ehas identify RUN.mcap` (no --model, --condition, --validate)')
            from ehas_control.identification.leg_problem import leg_problem_from_run
            prob = leg_problem_from_run(rig, run, **leg)
        else:
            prob = idn.problem_from_run(rig, run, model=model, cycles=min(3.0, rig.demand.cycles))
    except ValueError as exc:
        raise ConfigError(f'{path}: {exc}') from exc
    return rig, prob


# ----------------------------------------------------------------------------- plain identification

def _de_report(args: argparse.Namespace, problem: Any, true: np.ndarray,
               out: dict[str, Any]) -> tuple[dict[str, np.ndarray], list[str]]:
    """DE: the best vector against the true values."""
    de = idn.identify_de(problem, seed=args.seed, maxiter=args.generations or 100)
    identified = {'identified_best': de.best}
    out.update(best_cost_m_s=de.best_cost, wall_time_s=de.wall_time, evaluations=de.evaluations,
               parameters={p.name: {'value': float(x), 'lower': p.lower, 'upper': p.upper, 'true': num(t),
                                    'rel_err': num(x / t - 1.0) if t else None}
                           for p, x, t in zip(problem.parameters, de.best, true)})
    text = [f'DE: best Is {de.best_cost:.4g} m s, {de.evaluations} simulations in {de.wall_time:.1f} s']
    text += [f"  {k:8s} {v['value'] / p.table_scale:.4g} {p.table_unit}" + (
        '' if v['true'] is None else f" (true {v['true'] / p.table_scale:.4g}, {100 * v['rel_err']:+.1f} %)")
        for (k, v), p in zip(out['parameters'].items(), problem.parameters)]
    return identified, text


def _ga_report(args: argparse.Namespace, problem: Any, true: np.ndarray, runs: int,
               out: dict[str, Any]) -> tuple[dict[str, np.ndarray], list[str]]:
    """RCGA: the mean/SD table (3.12f,g), the bias table and the convergence plot."""
    def progress(gen: int, active: int, best: Any) -> None:
        sys.stderr.write(f'\ridentify: generation {gen:3d}, {active:2d} runs active, best Is '
                         f'{float(np.min(best)):.4g} m s ')
        sys.stderr.flush()

    settings = idn.GASettings(max_generations=args.generations) if args.generations else None
    res = idn.identify(problem, runs=runs, seed=args.seed, settings=settings, progress=progress)
    sys.stderr.write('\n')
    bias = idn.bias_report(res, true)
    identified = {'identified_mean': res.mean, 'identified_best': res.estimates[int(np.argmin(res.costs))]}
    params = {}
    for p in problem.parameters:
        b = dict(bias[p.name])
        params[p.name] = dict(res.summary()[p.name], rel_err=b.pop('rel_bias'), **b)
    out.update(runs=runs, wall_time_s=res.wall_time, evaluations=res.evaluations,
               candidates_per_second=res.candidates_per_second, best_cost_m_s=float(np.min(res.costs)),
               parameters=params)
    text = [res.table(), idn.format_bias_table(res, bias)]
    if not args.no_plots:
        path = beside(args.mcap, f'identification_{args.model}.png')
        out['plot'] = idn.plot_convergence(res, str(path))
        text.append(f'convergence plot: {path}')
    return identified, text


def _leg_fit_report(args: argparse.Namespace, method: str, runs: int, rig: Any, problem: Any
                    ) -> tuple[dict[str, Any], list[str], dict[str, np.ndarray]]:
    """The leg's friction identification (thesis sec. 4.6, spec manipulators 3.7): the same RCGA/DE
    reports as the bench (mean/SD table, bias vs the rig's true values), and per actuator the Is of the
    identified and of the true friction in the model, beside the quantisation floor."""
    true = problem.true_values(rig)
    m = problem.meta
    text = [f'{args.mcap}: rig {rig.name}, {rig.controller.type} on the {m["plan"]} plan at {m["frequency_hz"]:g} Hz, '
            f'{problem.duration:g} s scored from t = {m["window_start_s"]:g} s, friction {problem.sharing} '
            f'({", ".join(problem.actuators)}), loads {m["loads"]}, known values: {m["known"]}, '
            f'P_p {m["supply_pressure_pa"] / 1e6:g} MPa']
    if rig.controller.type != 'pid':
        text.append(f'  note: the thesis identifies from a PID run (spec 3.7); this one ran {rig.controller.type}')
    out: dict[str, Any] = {'method': method, 'model': problem.kind, 'recording': str(args.mcap), 'rig': rig.name,
                           'controller': rig.controller.type, 'plan': m['plan'], 'frequency_hz': m['frequency_hz'],
                           'duration_s': problem.duration, 'sharing': problem.sharing,
                           'actuators': list(problem.actuators),
                           'settings': {k: (num(v) if isinstance(v, float) else v) for k, v in m.items()},
                           'quantisation_floor_m_s': problem.quantisation_floor}
    largs = argparse.Namespace(**{**vars(args), 'model': problem.kind})
    if method == 'de':
        identified, more = _de_report(largs, problem, true, out)
    else:
        identified, more = _ga_report(largs, problem, true, runs, out)
    for prm in out['parameters'].values():           # no thesis SD for the leg: NaN is not JSON
        for k, v in list(prm.items()):
            if isinstance(v, float):
                prm[k] = num(v)
    key = 'identified_mean' if 'identified_mean' in identified else 'identified_best'
    per = {}
    for label, x in (('identified', identified[key]), ('true', true)):
        c = problem.actuator_costs(np.asarray(x)[None, :])[0] if np.all(np.isfinite(x)) else None
        per[label] = None if c is None else {a: num(ci) for a, ci in zip(problem.actuators, c)}
    out['actuator_Is_m_s'] = per
    more.append(f'Is per actuator [m s] (floor {problem.quantisation_floor / len(problem.actuators):.3g} each): '
                + '; '.join(f'{lab} ' + ', '.join(f'{a} {v:.4g}' for a, v in d.items())
                            for lab, d in per.items() if d))
    return out, text + more, identified


def fit_report(args: argparse.Namespace, method: str, runs: int, rig: Any, problem: Any
               ) -> tuple[dict[str, Any], list[str], dict[str, np.ndarray]]:
    """Identification of ``problem`` (recorded on ``rig``) by ``method``: the results dict, the text and
    the identified vectors (``identified_mean`` / ``identified_best``) for :func:`validation_report`.
    A leg rig's problem goes to the leg's friction report."""
    if is_leg(rig):
        return _leg_fit_report(args, method, runs, rig, problem)
    act = rig.actuators[0]
    true = idn.decision_values(problem.parameters, act.plant)
    head = (f'{args.mcap}: rig {rig.name}, {rig.controller.type} at {rig.demand.frequency:g} Hz, '
            f'{problem.duration:g} s scored, model {args.model}')
    text = [head]
    if rig.controller.type != 'pi':
        text.append(f'  note: the thesis identifies from a PI-only run; this one ran {rig.controller.type}')
    out: dict[str, Any] = {'method': method, 'model': args.model, 'recording': str(args.mcap),
                           'rig': rig.name, 'controller': rig.controller.type,
                           'frequency_hz': rig.demand.frequency, 'duration_s': problem.duration}
    if method == 'de':
        identified, more = _de_report(args, problem, true, out)
    else:
        identified, more = _ga_report(args, problem, true, runs, out)
    return out, text + more, identified


# ----------------------------------------------------------------------------- --validate

def _prediction_text(recs: list[Any], table: list[Any], labels: dict[str, str], models: dict[str, Any],
                     refs: dict[str, Any], missing: dict[str, str], plots: list[str]) -> list[str]:
    """The prediction table and the Is ratios of the identified model to the references."""
    text = ['open-loop prediction of the recorded y from the recorded voltage (Is (3.12d), '
            'IAE (3.17a) of prediction vs recording):']
    text.append(idn.format_predictions(table, labels))
    best_key = 'identified_mean' if 'identified_mean' in models else 'identified_best'
    text.append(f'  Is of the {labels[best_key]} / Is of the reference:')
    for (role, path, hrig, _hp), (_t, _p, preds) in zip(recs, table):
        gains = ', '.join(f'{preds[best_key].Is / preds[k].Is:.3g} {k}'
                          for k in refs if math.isfinite(preds[k].Is) and preds[k].Is > 0)
        text.append(f'    {role:9s} {hrig.controller.type:6s} {hrig.demand.frequency:4g} Hz: {gains}')
    for k, why in missing.items():
        text.append(f'  {labels[k]}: not available ({why})')
    if plots:
        text.append('prediction plots: ' + ', '.join(plots))
    return text


def validation_report(args: argparse.Namespace, rig: Any, problem: Any, identified: dict[str, np.ndarray]
                      ) -> tuple[dict[str, Any], list[str]]:
    """``--validate``: the identified and reference models' open-loop predictions of the identification
    recording (in-sample) and of the held-out recordings ``args.validate``."""
    act = rig.actuators[0]
    labels = idn.prediction_labels(args.model)
    refs, missing = idn.reference_models(problem, act.models[args.model], act.plant)
    models = {**{k: problem.model_for(x) for k, x in identified.items()}, **refs}
    recs = ([('in-sample', args.mcap, rig, problem)]
            + [('held-out', h, *problem_of(h, args.model)) for h in args.validate])
    val: dict[str, Any] = {'models': {k: {
        'label': labels[k], 'friction_model': m.friction_model, 'leakage_model': m.leakage_model,
        'parameters': {n: num(x) for n, x in zip(problem.names, idn.decision_values(problem.parameters, m))}}
        for k, m in models.items()}, 'missing': missing, 'recordings': [], 'plots': []}
    table = []
    for role, path, hrig, hprob in recs:
        preds = idn.validate(models, hprob, hrig.demand.amplitude)
        entry = {'role': role, 'mcap': str(path), 'rig': hrig.name, 'controller': hrig.controller.type,
                 'frequency_hz': hrig.demand.frequency, 'amplitude_m': hrig.demand.amplitude,
                 'duration_s': hprob.duration, 'quantisation_floor_m_s': hprob.quantisation_floor,
                 'predictions': {k: {n: num(v) for n, v in p.as_dict().items()} for k, p in preds.items()}}
        title = (f'{role} {path} ({hrig.controller.type}, {hrig.demand.frequency:g} Hz'
                 + (f', rig {hrig.name}' if hrig.name != rig.name else '') + ')')
        if hrig.name != rig.name:
            entry['note'] = f'recorded on rig {hrig.name}, identified on {rig.name}'
        table.append((title, hprob, preds))
        val['recordings'].append(entry)
        if not args.no_plots:
            tag = 'in_sample' if role == 'in-sample' else run_label(path)
            ppath = beside(args.mcap, f'prediction_{args.model}_{tag}.png')
            val['plots'].append(idn.plot_prediction(
                hprob, preds, str(ppath), labels=labels,
                title=f'{args.model.upper()} model identified on {run_label(args.mcap)}\n'
                      f'{role}: {run_label(path)}'))
    return val, _prediction_text(recs, table, labels, models, refs, missing, val['plots'])


# ----------------------------------------------------------------------------- --condition

def _fit_condition(args: argparse.Namespace, method: str, runs: int, settings: Any, de_iter: int,
                   prob: Any, tag: str) -> Any:
    """RCGA or DE runs of one problem, with progress on stderr."""
    def progress(i: int, left: int, best: Any) -> None:
        sys.stderr.write(f'\ridentify ({tag}): {"generation" if method == "ga" else "run"} {i + 1:3d}, '
                         f'{left:2d} runs {"active" if method == "ga" else "left"}, best Is '
                         f'{float(np.min(best)):.4g} m s ')
        sys.stderr.flush()
    if method == 'ga':
        res = idn.identify(prob, runs=runs, seed=args.seed, settings=settings, progress=progress)
    else:
        res = idn.identify_de_runs(prob, runs=runs, seed=args.seed, maxiter=de_iter, progress=progress)
    sys.stderr.write('\n')
    return res


def _identification_entry(res: Any, truth: Any) -> dict[str, Any]:
    """One condition identification as JSON: best Is, effort, and per parameter mean, SD, bound, truth."""
    hits = idn.bound_hits(res.mean, res.lower, res.upper)
    return {'best_cost_m_s': float(np.min(res.costs)), 'wall_time_s': res.wall_time,
            'evaluations': res.evaluations, 'generations': [int(g) for g in res.generations],
            'parameters': {p.name: {'mean': float(m), 'sd': float(sd), 'sd_percent': num(sp),
                                    'at_bound': h, 'true': num(t), 'lower': p.lower, 'upper': p.upper,
                                    'unit': p.unit}
                           for p, m, sd, sp, h, t in zip(res.parameters, res.mean, res.sd, res.sd_percent,
                                                         hits, truth)}}


def _condition_changes(args: argparse.Namespace, fit: Any, rig_a: Any, rig_b: Any, prob_b: Any, cond_b: Any,
                       res_a: Any, true_a: Any, out: dict[str, Any], text: list[str]) -> Any:
    """``--baseline``: identify the baseline, the changes against it and their readings."""
    act_b = rig_b.actuators[0]
    true_b = idn.aged_decision_values(cond_b.parameters, act_b.plant, act_b.ageing, cond_b.duration)
    res_b = fit(cond_b, 'baseline')
    vm = idn.friction_speed(prob_b)
    try:
        th = idn.ConditionThresholds(significance=args.significance, min_relative=args.min_change)
    except ValueError as exc:
        raise ConfigError(f'--significance / --min-change: {exc}') from exc
    changes = idn.condition_changes(res_b, res_a, thresholds=th, v_m=vm, true_baseline=true_b,
                                    true_aged=true_a)
    findings = idn.condition_findings(changes)
    out.update(baseline_rig=rig_b.name, friction_speed_m_s=vm,
               thresholds={'significance_sd': th.significance, 'min_relative': th.min_relative,
                           'min_piston_leakage': th.min_piston_leakage},
               identifications={'baseline': _identification_entry(res_b, true_b),
                                'aged': _identification_entry(res_a, true_a)},
               changes={k: {n: (num(x) if isinstance(x, float) else x) for n, x in c.items()}
                        for k, c in changes.items()},
               findings=findings)
    for role, path, rg, res in (('baseline', args.baseline, rig_b, res_b),
                                ('aged    ', args.mcap, rig_a, res_a)):
        text.append(f'{role} {path} (rig {rg.name}): best Is {float(np.min(res.costs)):.4g} m s, '
                    f'{res.evaluations} simulations in {res.wall_time:.1f} s')
    text.append(idn.format_condition_table(res_a, changes, th))
    return {'baseline': res_b, 'aged': res_a}


def condition_report(args: argparse.Namespace, method: str, runs: int) -> tuple[dict[str, Any], list[str]]:
    """``--condition``: re-identification of the condition set (thesis sec. 4.6 step 2) on ``args.mcap``
    and, with ``args.baseline``, on the baseline with the same seeds and settings."""
    de_iter = args.generations or 300
    settings = idn.GASettings(max_generations=args.generations) if args.generations else idn.GASettings()

    def fit(prob: Any, tag: str) -> Any:
        return _fit_condition(args, method, runs, settings, de_iter, prob, tag)

    ref = args.baseline or args.mcap
    rig_b, prob_b = problem_of(ref, args.model)
    fixed = args.fixed or ('identified' if args.baseline else 'catalogue')
    catalogue = rig_b.actuators[0].models['osff']
    out: dict[str, Any] = {'set': 'condition', 'method': method, 'model': 'osff', 'recording': str(args.mcap),
                           'baseline': args.baseline, 'runs': runs, 'seed': args.seed,
                           'max_generations': settings.max_generations if method == 'ga' else de_iter,
                           'fixed': fixed}
    text = [f'condition re-identification (thesis sec. 4.6): {method.upper()}, {runs} runs, seed {args.seed}']
    if fixed == 'identified':
        std = fit(prob_b, f'{"baseline" if args.baseline else "recording"} OSFF (3.12c)')
        base_model = prob_b.model_for(std.mean)
        out['fixed_identification'] = {'recording': str(ref), 'best_cost_m_s': float(np.min(std.costs)),
                                       'parameters': {n: float(x) for n, x in zip(prob_b.names, std.mean)}}
        text.append(f'fixed values: OSFF (3.12c) identification of {ref} (mean of the runs; best Is '
                    f'{float(np.min(std.costs)):.4g} m s): ' + ', '.join(
                        f'{p.name} {x / p.table_scale:.4g} {p.table_unit}'
                        for p, x in zip(prob_b.parameters, std.mean)))
    else:
        base_model = catalogue
        text.append('fixed values: the catalogue (rig file Table 3.1 and Table 3.3 means)')
    cond_b = idn.condition_problem(prob_b, base_model)
    out['bounds'] = {p.name: {'lower': p.lower, 'upper': p.upper, 'unit': p.unit,
                              'tied': list(p.tied)} for p in cond_b.parameters}
    rig_a, prob_a = problem_of(args.mcap, args.model)
    act_a = rig_a.actuators[0]
    if rig_a.actuators[0].models['osff'] != catalogue:
        text.append(f'  note: the catalogue of rig {rig_a.name} differs from that of {rig_b.name}; '
                    f'both are identified on the values fixed above')
    for path, rg in {args.mcap: rig_a, **({args.baseline: rig_b} if args.baseline else {})}.items():
        if rg.controller.type != 'pi':
            text.append(f'  note: {path} ran {rg.controller.type}; the thesis identifies from a PI-only run')
    cond_a = idn.condition_problem(prob_a, base_model)
    true_a = idn.aged_decision_values(cond_a.parameters, act_a.plant, act_a.ageing, cond_a.duration)
    out['rig'] = rig_a.name
    res_a = fit(cond_a, 'aged' if args.baseline else 'recording')
    if args.baseline:
        conv = _condition_changes(args, fit, rig_a, rig_b, prob_b, cond_b, res_a, true_a, out, text)
    else:
        bias = idn.bias_report(res_a, true_a)
        out.update(identifications={'recording': _identification_entry(res_a, true_a)},
                   parameters={k: {n: (num(x) if isinstance(x, float) else x) for n, x in b.items()}
                               for k, b in bias.items()})
        text += [res_a.table(), idn.format_bias_table(res_a, bias)]
        conv = {'condition set': res_a}
    if not args.no_plots:
        path = beside(args.mcap, 'identification_condition.png')
        out['plot'] = idn.plot_convergence(conv, str(path),
                                           title='condition re-identification (thesis sec. 4.6)')
        text.append(f'convergence plot: {path}')
    return out, text

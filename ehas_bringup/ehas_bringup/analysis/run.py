"""Analysis of a recorded run: MCAP -> per-tick arrays -> the thesis indices, timing figures, plots.

The arrays have the simulator's columns (``run_data.COLUMNS``), so a lockstep
recording and ``ehas sim`` are compared column by column and scored by the same
:func:`ehas_bringup.analysis.run_data.evaluate`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from ehas_plant.errors import RigError
from ehas_plant.rig.description import rig_from_dict
from ehas_plant.runtime.channel_codec import ChannelCodec, parse_joint_state
from ehas_plant.runtime.message_guard import Rejected
from ehas_plant.runtime.topics import (TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_PLANT_STATE, TOPIC_TASK_DEMAND,
                                       TOPIC_TASK_MEASURED, command_topic,
                                       parameters_to_raw)

from ehas_control.monitoring.monitor import ConditionMonitor, ConditionStatus, demand_phase

from ..recording.mcap_reader import read_raw_messages
from .run_data import RunData, column_names, evaluate

__all__ = ['AnalysisError', 'load_run', 'timing_figures', 'analyze', 'plot_run', 'condition_trend']


class AnalysisError(RigError):
    """A recording cannot be analysed (missing topic, no rig description, inconsistent ticks)."""


def _rig_of_run(mcap: Path):
    """The rig as the run's nodes had it: the description embedded in the recording (attachment or the
    latched /ehas/rig_description topic), else, for a recording made before they carried one, the params
    file beside it (run dir)."""
    import yaml
    from ..recording.mcap_reader import rig_description
    if not mcap.is_file():
        raise AnalysisError(f'no such file: {mcap}')
    text = rig_description(mcap)
    if text is not None:
        return rig_from_dict(yaml.safe_load(text), source=f'{mcap} (embedded rig description)')
    for cand in (mcap.parent / 'params.yaml', mcap.with_suffix('.params.yaml')):
        if cand.exists():
            doc = yaml.safe_load(cand.read_text())
            from ehas_plant.rig.schema import flatten
            # older runs: the rig under '/**'; since issue 11 each rig node's own section carries it
            sections = [doc.get('/**')] + [v for k, v in doc.items() if k != '/**']
            flat = next((flatten(s['ros__parameters']) for s in sections
                         if isinstance(s, dict) and 'rig' in (s.get('ros__parameters') or {})), None)
            if flat is None:
                continue
            return rig_from_dict(parameters_to_raw(flat), source=str(cand))
    raise AnalysisError(f'{str(mcap)!r} carries no rig description and has no params.yaml beside it: '
                        f'cannot tell which rig and controller ran')


def load_run(mcap: str | Path) -> tuple[RunData, dict[str, Any]]:
    """Read a recording into per-tick columns (keyed by header stamp) plus raw timing data.

    The columns are the simulator's (:func:`~ehas_bringup.analysis.run_data.column_names`) for any rig: one
    actuator's plain names, or ``<actuator>/<column>`` with the task space and the true mechanism."""
    mcap = Path(mcap)
    rig = _rig_of_run(mcap)
    names = [a.name for a in rig.actuators]
    topics = {TOPIC_DEMAND: 'demand', TOPIC_MEASUREMENTS: 'meas', TOPIC_COIL: 'coil', TOPIC_PLANT_STATE: 'state'}
    topics.update({command_topic(a): f'cmd:{a}' for a in names})
    if rig.plan is not None:
        topics.update({TOPIC_TASK_DEMAND: 'task_demand', TOPIC_TASK_MEASURED: 'task_meas'})
    rows: dict[str, dict[int, list[float]]] = {v: {} for v in topics.values()}
    log_times: dict[str, dict[int, int]] = {v: {} for v in topics.values()}
    counts = {v: 0 for v in topics.values()}
    channel_names: dict[str, list[str]] = {}
    # every rig topic is a JointState with the run's fixed channel names: its first message read in full, the
    # rest by that layout (ChannelCodec: two struct reads a message, ~10x cheaper than an rclpy message object)
    codecs: dict[str, ChannelCodec] = {}
    for raw in read_raw_messages(mcap, topics=list(topics)):
        key = topics[raw.topic]
        try:
            codec = codecs.get(key)
            if codec is None:
                first = parse_joint_state(raw.data, raw.topic)
                codec = codecs[key] = ChannelCodec(first.name, raw.topic)
                channel_names[key] = list(first.name)
            try:
                st, values = codec.decode(raw.data)
            except Rejected as exc:
                if exc.kind == 'malformed':
                    raise
                sample = parse_joint_state(raw.data, raw.topic)   # another layout of the same topic
                st, values = sample.stamp_ns, sample.position
        except Rejected as exc:
            raise AnalysisError(f'{str(mcap)!r}: a message on {raw.topic} at log time {raw.log_time_ns} ns cannot '
                                f'be read: {exc}') from None
        rows[key][st] = list(values)
        log_times[key][st] = raw.log_time_ns
        counts[key] += 1
    missing = [t for t, k in topics.items() if not rows[k]]
    if missing:
        raise AnalysisError(f'{str(mcap)!r}: no messages on {missing}')
    cmd0 = f'cmd:{names[0]}'
    common = sorted(set.intersection(*(set(r) for r in rows.values())))
    if common and len(common) >= 0.99 * len(rows['meas']):
        # lockstep: every topic carries every tick's stamp
        series = {k: [r[st] for st in common] for k, r in rows.items()}
        join = 'stamp'
    else:
        # realtime: each node stamps with its own clock (all wall clock); put every topic on the commands'
        # samples (the measurement each command answers) by holding its newest value at or before that
        # time, over the span the plant ran: after its last tick the io_module still samples the frozen
        # rig and the controller still answers, but those commands never reach a plant
        state = sorted(rows['state'])
        common = [st for st in sorted(rows[cmd0]) if state[0] <= st <= state[-1]]
        series = {k: _hold(r, common) for k, r in rows.items()}
        join = 'zero-order hold on the command samples'
    n = len(common)
    if n == 0:
        raise AnalysisError(f'{str(mcap)!r}: no controller command recorded')
    na = len(names)
    mech = channel_names['state'][5 * na + 3:]
    task_dem = channel_names.get('task_demand', [])
    task_meas = channel_names.get('task_meas', [])
    out_cols = column_names(rig, tuple(task_dem), tuple(mech), tuple(task_meas))
    single = out_cols[0] == 't' and 'y' in out_cols

    def key(a: str, c: str) -> str:
        return c if single else f'{a}/{c}'
    cols = {c: np.empty(n) for c in out_cols}
    t0 = common[0]
    for i, st in enumerate(common):
        m, o, s = series['meas'][i], series['coil'][i], series['state'][i]
        d = series['demand'][i]
        cols['t'][i] = (st - t0) * 1e-9
        cols['p_pump'][i], cols['q_pump'][i] = m[na], m[na + 1]
        cols['true_pp'][i], cols['true_qp'][i] = s[5 * na], s[5 * na + 1]
        for j, a in enumerate(names):
            c = series[f'cmd:{a}'][i]
            vals = {'yd': d[4 * j], 'yd1': d[4 * j + 1], 'yd2': d[4 * j + 2], 'yd3': d[4 * j + 3], 'y': m[j],
                    'voltage': c[0], 'coil': o[j], 'v_f0': c[2], 'v_fl': c[3], 'v_fbeta': c[4], 'v_b': c[5],
                    'error': c[6], 'p_pump_est': c[7], 'p_cap_est': c[8], 'p_rod_est': c[9],
                    'true_y': s[5 * j], 'true_v': s[5 * j + 1], 'true_pc': s[5 * j + 2], 'true_pr': s[5 * j + 3],
                    'spool': s[5 * j + 4]}
            for k, v in vals.items():
                cols[key(a, k)][i] = v
        if task_dem:
            for ch, v in zip(task_dem, series['task_demand'][i]):
                cols[f'{ch}_d'][i] = v
            for ch, v in zip(task_meas, series['task_meas'][i]):
                cols[ch][i] = v
        for jm, ch in enumerate(mech):
            cols[f'true/{ch}'][i] = s[5 * na + 3 + jm]
    rows['cmd'] = rows[cmd0]          # the first valve's commands: the timing figures' samples
    counts['cmd'] = counts[cmd0]
    raw = {'stamps': np.array(common, dtype=np.int64), 'counts': counts, 'log_times': log_times, 'join': join,
           'latencies': [v[na] for v in rows['coil'].values() if len(v) > na],
           'all_stamps': {k: np.array(sorted(r), dtype=np.int64) for k, r in rows.items()}}
    return RunData(cols, rig, {'source': str(mcap)}), raw


def _hold(rows: dict[int, list[float]], at: list[int]) -> list[list[float]]:
    """Values of ``rows`` (stamp -> values) held at each time in ``at`` (the first value before its stamp)."""
    stamps = np.array(sorted(rows), dtype=np.int64)
    idx = np.searchsorted(stamps, np.array(at, dtype=np.int64), side='right') - 1
    idx = np.clip(idx, 0, len(stamps) - 1)
    return [rows[int(stamps[i])] for i in idx]


def timing_figures(raw: dict[str, Any], tick: float) -> dict[str, Any]:
    """Achieved rate, missed ticks and sample-to-command latency, from the recording.

    Rate and missed ticks from the measurement stamps (the I/O loop's samples);
    sample-to-command latency as the io_module measured it (the age of the sample a
    command answers when the io_module took the command, a channel of /ehas/coil).
    """
    st = raw['all_stamps']['meas'].astype(float) * 1e-9
    out: dict[str, Any] = {'samples': int(st.size)}
    if st.size > 1:
        dur = st[-1] - st[0]
        gaps = np.diff(st)
        out['achieved_rate_hz'] = (st.size - 1) / dur if dur > 0 else float('nan')
        expected = int(round(dur / tick)) + 1
        out['missed_ticks'] = max(0, expected - int(st.size))
        out['missed_ticks_pct'] = 100.0 * out['missed_ticks'] / expected if expected else 0.0
        out['max_gap_ms'] = float(gaps.max() * 1e3)
    # when the loop closed: the first command against the plant's first tick (0 in lockstep; in realtime
    # the planner's first demand, ~0.05-0.08 s; docs/timing.md for a run where it came late)
    cmd, state = raw['all_stamps']['cmd'], raw['all_stamps']['state']
    if cmd.size and state.size:
        out['first_command_s'] = float((int(cmd[0]) - int(state[0])) * 1e-9)
    # the io_module's own measure: age of the answered sample when it took each command (coil channel)
    lat = np.array(raw['latencies'], dtype=float) * 1e3
    lat = lat[lat > 0.0]
    if lat.size:
        out.update(latency_p50_ms=float(np.percentile(lat, 50)), latency_p99_ms=float(np.percentile(lat, 99)),
                   latency_max_ms=float(lat.max()))
    return out


class _Cmd:
    """The fields of a VoltageCommand the monitor reads, from recorded columns."""

    __slots__ = ('v_b', 'error', 'unsaturated', 'p_cap_est', 'p_rod_est')


def monitored(rig) -> bool:
    """Whether the condition monitor runs on this rig: the one-valve bench (its phases follow the bench's
    sinusoid; the leg's and the bank's monitors are not built)."""
    return rig.plan is None and len(rig.actuators) == 1


def condition_trend(run: RunData, monitor: ConditionMonitor | None = None) -> list[ConditionStatus]:
    """Replay the controller's condition monitor over a run's columns (one status per completed cycle).

    The same per-tick inputs as the node's monitor (demand phase from y_d, y_d'; v_b; e;
    V_f0 + v_fl + v_fbeta + v_b, the unsaturated voltage; the feedforward's P_cf, P_rf), so a lockstep
    recording gives the
    node's verdicts.
    """
    mon = monitor or ConditionMonitor()
    amp, freq = run.rig.demand.amplitude, run.rig.demand.frequency
    c = run.columns
    cmd = _Cmd()
    out = []
    for i in range(len(run)):
        cmd.v_b = float(c['v_b'][i])
        cmd.error = float(c['error'][i])
        cmd.unsaturated = float(c['v_f0'][i]) + float(c['v_fl'][i]) + float(c['v_fbeta'][i]) + cmd.v_b
        cmd.p_cap_est = float(c['p_cap_est'][i])
        cmd.p_rod_est = float(c['p_rod_est'][i])
        st = mon.update(float(c['t'][i]), demand_phase((c['yd'][i], c['yd1'][i]), amp, freq), cmd)
        if st is not None:
            out.append(st)
    if len(run):
        st = mon.finish(float(c['t'][-1]))
        if st is not None:
            out.append(st)
    return out


def condition_summary(trend: list[ConditionStatus]) -> dict[str, Any]:
    """JSON shape of a condition trend: per monitored cycle, and the worst level."""
    mon = [s for s in trend if s.state == 'monitor']
    worst = max((s.level for s in mon), default=0)
    return {'worst_level': ('OK', 'WARN', 'ERROR')[worst], 'baseline_cycles': sum(s.state == 'baseline' for s in trend),
            'cycles': [{'cycle': s.cycle, 'level': s.level_name, 'score': s.score, 'error_ratio': s.error_ratio,
                        'reversal_share': s.reversal_share, 'offset_share': s.offset_share,
                        'pressure_difference_pa': s.pressure_difference,
                        'velocity_corr': s.velocity_corr, 'likely_cause': s.likely_cause} for s in mon]}


def analyze(mcap: str | Path, loaded: tuple[RunData, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Indices (the ``ehas sim`` JSON shape), timing figures and condition trend of a recording (``loaded``: its
    :func:`load_run`, when the caller has read it already, e.g. to plot it too)."""
    run, raw = load_run(mcap) if loaded is None else loaded
    res = evaluate(run)
    if monitored(run.rig):          # the one-valve bench: its condition monitor and its sinusoid's amplitude
        res['condition'] = condition_summary(condition_trend(run))
        res['amplitude_m'] = run.rig.demand.amplitude
    res['timing'] = timing_figures(raw, run.rig.timing.tick)
    res['message_counts'] = raw['counts']
    res['source'] = str(mcap)
    return res


#: the run plot's fixed layout (figure fractions): ``tight_layout`` measured every label once more before the
#: drawing, 0.21-0.26 s of the 0.6-0.7 s that plot took at the end of every ``./ehas run`` (docs/timing.md,
#: "Session 19")
RUN_PLOT_MARGINS = dict(left=0.08, right=0.92, top=0.96, bottom=0.05, hspace=0.12)


def save_png(fig, path: Path, dpi: int = 110, margins: dict[str, float] | None = None) -> str:
    """Lay out (``tight_layout``, or the fixed ``margins`` of ``Figure.subplots_adjust``), write and close a
    pyplot figure; returns the path as text."""
    import matplotlib.pyplot as plt
    if margins is None:
        fig.tight_layout()
    else:
        fig.subplots_adjust(**margins)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


def plot_run(run: RunData, out: Path) -> list[str]:
    """PNG plots: demand vs response, error, voltage and its components, pump pressure and flow."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    if run.rig.mechanism_type == 'quadruped_body':
        from ..reports.quadruped import plot_quadruped_run
        return [plot_quadruped_run(run, out)]
    if run.rig.plan is not None:
        return [plot_task_run(run, out)]
    col = run.actuator(run.rig.actuators[0].name)     # a bank's first valve (every valve alike)
    t = col['t']
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, col['yd'] * 1e3, label='demand $y_d$')
    ax[0].plot(t, col['y'] * 1e3, label='measured $y$')
    ax[0].set_ylabel('position [mm]')
    ax[0].legend()
    ax[1].plot(t, col['error'] * 1e3, color='C3')
    ax[1].set_ylabel('error [mm]')
    ax[2].plot(t, col['coil'], label='coil $V$', lw=1.2)
    for c, lab in (('v_f0', '$V_{f0}$'), ('v_fl', '$v_{fl}$'), ('v_fbeta', r'$v_{f\beta}$'), ('v_b', '$v_b$')):
        ax[2].plot(t, col[c], label=lab, lw=0.8)
    ax[2].set_ylabel('voltage [V]')
    ax[2].legend(ncol=5, fontsize=8)
    ax[3].plot(t, col['p_pump'] / 1e6, label='pump pressure [MPa]')
    ax3 = ax[3].twinx()
    ax3.plot(t, col['q_pump'] * 6e4, color='C1', label='pump flow [L/min]')
    ax[3].set_ylabel('pressure [MPa]')
    ax3.set_ylabel('flow [L/min]')
    ax[3].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, alpha=0.3)
    r = run.rig
    fig.suptitle(f'{r.name} {r.controller.type.upper()} {r.demand.frequency:g} Hz ({r.pump_mode.upper()} pump)')
    paths = [save_png(fig, out / 'run.png', margins=RUN_PLOT_MARGINS)]
    trend = [s for s in condition_trend(run) if s.state == 'monitor'] if monitored(run.rig) else []
    if trend:
        mon = ConditionMonitor()
        fig, ax = plt.subplots(figsize=(7, 3.5))
        cyc = [s.cycle for s in trend]
        ax.plot(cyc, [s.score for s in trend], 'o-', label='feedback deviation / cycle voltage')
        ax.axhline(mon.warn, color='C1', ls='--', label='WARN')
        ax.axhline(mon.error, color='C3', ls='--', label='ERROR')
        ax.set_xlabel('cycle')
        ax.set_ylabel('score')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        last = trend[-1]
        ax.set_title(f'condition: {last.level_name}' + (f' ({last.likely_cause})' if last.likely_cause else ''),
                     fontsize=8)
        paths.append(save_png(fig, out / 'condition.png'))
    return paths


def plot_task_run(run: RunData, out: Path) -> str:
    """PNG of a leg run: the foot path in x-z (demand, measured), each actuator's demand, error and voltage."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = [a.name for a in run.rig.actuators]
    t = run['t']
    fig = plt.figure(figsize=(11, 8))
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.6))
    ax = fig.add_subplot(grid[:, 0])
    ax.plot(run['foot/x_d'] * 1e3, run['foot/z_d'] * 1e3, label='demand', lw=1.5)
    ax.plot(run['foot/x'] * 1e3, run['foot/z'] * 1e3, label='measured (FK of the LVDTs)', lw=0.9)
    ax.set_xlabel('foot x [mm]')
    ax.set_ylabel('foot z [mm]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    rows = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    for a in names:
        c = run.actuator(a)
        rows[0].plot(t, c['yd'] * 1e3, lw=1.2, label=f'{a} demand')
        rows[0].plot(t, c['y'] * 1e3, lw=0.8, ls='--', label=f'{a} measured')
        rows[1].plot(t, c['error'] * 1e3, lw=0.9, label=a)
        rows[2].plot(t, c['coil'], lw=0.9, label=a)
    for r, lab in zip(rows, ('stroke [mm]', 'error [mm]', 'coil voltage [V]')):
        r.set_ylabel(lab)
        r.grid(True, alpha=0.3)
        r.legend(fontsize=7, ncol=2)
        r.axvline(run.rig.score_start, color='0.5', ls=':', lw=0.8)
    rows[2].set_xlabel('t [s] (dotted: end of the settling hold, start of the scored plan)')
    rg = run.rig
    fig.suptitle(f'{rg.name} {rg.controller.type.upper()} {rg.plan.type} {rg.plan.frequency:g} Hz')
    return save_png(fig, out / 'run.png')

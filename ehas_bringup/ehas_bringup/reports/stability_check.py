"""Closed-loop check of the extended Routh verdicts: simulate the same gains on the emulated rig.

The criterion of :mod:`ehas_control.stability.routh` (3.15f) judges a linearised, frozen-coefficient
fourth-order model of the error dynamics (3.14a) without saturation, spool lag, sampling or
quantisation. This module runs the offline closed-loop simulator (:func:`.simulator.simulate`,
the same core objects as the ROS graph) with the same controller, gains and demand, and
classifies each run with the measured quantities below. Canonical call::

    rig = load_rig('single_cylinder')
    res = closed_loop_check(rig, 'osffpi', kp=180.0, ki=100.0, frequency=1.0)
    res.verdict, res.to_json()
    agreement(criterion_stable=True, closed_loop=res)

Classification (thresholds are the fields of :class:`Thresholds`, all named and documented):

* **bounded**: the run completes (no :class:`~ehas_plant.errors.SimulationError`), the tracking
  error e = y_d - y stays within ``error_bound_fraction`` x amplitude over the whole run, the
  piston never touches an end stop the demand is not at (contact at y = 0 while y_d is within
  the error bound of 0 is normal: the demand (3.12a) starts each cycle at y_d = 0, on the stop),
  and no chamber pressure exceeds ``pressure_limit`` (default: the rig's VD relief setting).
* **sustained oscillation**: over the scored cycles (the first ``settle_cycles`` are skipped)
  the error is split at f_c = max(``osc_min_frequency``, ``osc_low_harmonics`` x f): below f_c
  lie the demand's low harmonics, i.e. ordinary tracking error (phase lag, friction at the
  reversals); the dominant oscillation frequency f_o is the peak of the error's spectrum at or
  above f_c. Its envelope is the rms of the error high-passed at f_c (causal Butterworth) over a
  sliding window of ``osc_envelope_periods`` periods of f_o. Two tests, by stroke length:

  - 'period count' (a stroke, half a demand cycle, holds at least ``osc_stroke_periods`` periods
    of f_o): the run oscillates if at least ``osc_power_fraction`` of the error's power lies at
    or above f_c and, in at least one stroke direction (extension: phase 0..0.5 of the cycle,
    retraction 0.5..1), the envelope stays at or above ``osc_rms_fraction`` x amplitude for at
    least ``osc_min_cycles`` periods of f_o per stroke. A ring-down excited by a velocity
    reversal (damping ratio zeta, from A0 to the threshold A_t) lasts ln(A0/A_t)/(2 pi zeta)
    periods, 2.6 for zeta = 0.1 and A0/A_t = 5, and fails; a limit cycle that lasts a stroke
    passes, also when only one stroke direction (the higher valve gain of extension) oscillates.
  - 'power share' (shorter strokes, demands above about 0.6 Hz for the rig's ~14 Hz loop mode):
    a ring-down and a limit cycle cannot be told apart within one stroke; the run oscillates if
    at least ``osc_power_fraction_short`` of the error's power lies at or above f_c (the loop
    mode, not the demand's harmonics, dominates the error) and its rms there is at least
    ``osc_rms_fraction`` x amplitude.
* **saturating**: at least ``saturation_fraction`` of the scored ticks have the valve command
  at the +-V_max limit.

The tracking indices (3.17a-d) and the RMS error are those of :func:`.indices.tracking_indices`
over the scored cycles. SI units throughout (mm only in :meth:`ClosedLoopResult.describe`).
No ROS dependency.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.description import Rig

from ..analysis.indices import tracking_indices
from ..offline.simulator import simulate

__all__ = ['Thresholds', 'DEFAULT_THRESHOLDS', 'ClosedLoopResult', 'oscillation_metrics', 'classify_run',
           'envelope', 'closed_loop_check', 'sweep_closed_loop', 'agreement', 'overall_agreement', 'with_effects',
           'plot_closed_loop']


@dataclass(frozen=True)
class Thresholds:
    """Named thresholds of the closed-loop classification (module docstring).

    Attributes
    ----------
    error_bound_fraction : float
        Bounded if max |e| <= this x demand amplitude a over the whole run (1.0: the error never
        exceeds the amplitude, i.e. the piston stays within the demand's 0..2a span +- a).
    pressure_limit : float or None
        Chamber pressure above which the run counts as a pressure excursion [Pa]; None takes
        the rig's VD relief setting (``effects.relief_pressure_vd``, 20.5 MPa).
    osc_min_frequency : float
        Lowest frequency counted as oscillation [Hz] (10 Hz: above the demand harmonics that
        carry the ordinary tracking error of 0.1-1 Hz demands, below the loop modes the rig
        shows: 12-15 Hz with its 15 Hz spool lag, ~135 Hz with a 200 Hz spool).
    osc_low_harmonics : float
        f_c is at least this many demand frequencies (3.5: the fundamental and the 2nd, 3rd
        harmonics are tracking error; sets f_c above 2.86 Hz).
    osc_power_fraction : float
        Least share of the scored error's power at or above f_c for the period-count test (0.05).
    osc_power_fraction_short : float
        Least share for the power-share test (0.25: the error is then dominated by the loop mode).
    osc_rms_fraction : float
        Oscillation amplitude threshold A_t: envelope (period-count test) or rms (power-share test)
        of the error at or above f_c, as a fraction of a (0.005: 0.1 mm at a = 20 mm, about 30
        times the LVDT noise of 3 um rms).
    osc_envelope_periods : float
        Length of the envelope's sliding rms window in periods of f_o (2).
    osc_min_cycles : float
        Least periods of f_o per stroke with the envelope at or above A_t for a sustained
        oscillation (6; a zeta = 0.1 ring-down from 5 A_t lasts 2.6).
    osc_stroke_periods : float
        Least periods of f_o in a stroke for the period-count test (12, twice ``osc_min_cycles``);
        shorter strokes use the power-share test.
    saturation_fraction : float
        Share of scored ticks at +-V_max from which the run counts as saturating.
    settle_cycles : float
        Demand cycles skipped (start-up transient) before the scored window.
    """

    error_bound_fraction: float = 1.0
    pressure_limit: float | None = None
    osc_min_frequency: float = 10.0
    osc_low_harmonics: float = 3.5
    osc_power_fraction: float = 0.05
    osc_power_fraction_short: float = 0.25
    osc_rms_fraction: float = 0.005
    osc_envelope_periods: float = 2.0
    osc_min_cycles: float = 6.0
    osc_stroke_periods: float = 12.0
    saturation_fraction: float = 0.01
    settle_cycles: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == 'pressure_limit':
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ConfigError(f'closed-loop threshold {f.name} = {v!r} must be finite and >= 0')
        for name in ('osc_power_fraction', 'osc_power_fraction_short', 'saturation_fraction'):
            if getattr(self, name) > 1.0:
                raise ConfigError(f'closed-loop threshold {name} = {getattr(self, name)!r} must be <= 1')
        for name in ('error_bound_fraction', 'osc_envelope_periods'):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f'closed-loop threshold {name} = {getattr(self, name)!r} must be > 0')


DEFAULT_THRESHOLDS = Thresholds()

#: Relative tolerance when comparing |V| with V_max (the controller outputs exactly +-V_max when it clamps).
_SAT_RTOL = 1e-9


@dataclass
class ClosedLoopResult:
    """One closed-loop run and its classification (SI units).

    Attributes
    ----------
    controller, kp, ki, frequency, amplitude, cycles
        The run: control law, K_P [V/m], K_I [V/(m s)], f [Hz], a [m], simulated cycles.
    scored_cycles : float
        Cycles after ``settle_cycles`` over which oscillation, saturation and indices are taken.
    bounded, oscillating, saturating : bool
        The classification (module docstring).
    failure : str or None
        The simulator's error message if the run stopped (non-finite state).
    max_abs_error : float
        max |e| over the whole run [m].
    indices : dict
        IAE, ISCE, IADE, IADCE (3.17a-d) and RMSE [m] over the scored cycles.
    saturation : float
        Share of scored ticks with |V| = V_max.
    hf_power_fraction : float
        Share of the scored error's power at or above ``cutoff_frequency``.
    cutoff_frequency : float
        f_c [Hz].
    hf_rms : float
        Rms of the error high-passed at f_c [m].
    dominant_frequency : float or None
        Peak of the error spectrum at or above f_c [Hz].
    stroke_periods : float
        Periods of the dominant frequency in one stroke (half a demand cycle).
    periods_above : dict
        Per stroke direction ('extension', 'retraction'): periods of the dominant frequency per
        stroke with the envelope at or above ``osc_rms_fraction`` x a.
    oscillation_test : str
        'period count', 'power share' or 'none' (no content at or above f_c), see the module docstring.
    stop_strikes : int
        Ticks in end-stop contact while the demand is farther than the error bound from that stop.
    stop_contact : float
        Share of all ticks in end-stop contact (including the demand's own visits to y = 0).
    max_chamber_pressure, min_chamber_pressure : float
        Extremes of the true P_c, P_r over the run [Pa].
    pressure_limit : float
        The limit used [Pa].
    wall_time : float
        Wall time of the simulation [s].
    t, error, voltage : ndarray
        Per-tick time [s], error [m] and valve command [V] (for plots; not in JSON).
    """

    controller: str
    kp: float
    ki: float
    frequency: float
    amplitude: float
    cycles: float
    scored_cycles: float
    bounded: bool
    oscillating: bool
    saturating: bool
    failure: str | None
    max_abs_error: float
    indices: dict
    saturation: float
    hf_power_fraction: float
    cutoff_frequency: float
    hf_rms: float
    dominant_frequency: float | None
    stroke_periods: float
    periods_above: dict
    oscillation_test: str
    stop_strikes: int
    stop_contact: float
    max_chamber_pressure: float
    min_chamber_pressure: float
    pressure_limit: float
    wall_time: float
    settle_time: float = 0.0
    t: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    error: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    voltage: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)

    @property
    def verdict(self) -> str:
        """'unbounded', 'bounded, sustained oscillation' or 'bounded', with ', saturating' if so."""
        base = 'unbounded' if not self.bounded else (
            'bounded, sustained oscillation' if self.oscillating else 'bounded')
        return base + (', saturating' if self.saturating else '')

    @property
    def unstable(self) -> bool:
        """What the simulation says against (3.15f): unbounded or in a sustained oscillation."""
        return (not self.bounded) or self.oscillating

    def describe(self) -> str:
        """One line for the terminal (mm, %, Hz)."""
        if self.failure:
            return f'{self.verdict}: simulation stopped: {self.failure}'
        dom = f'{self.dominant_frequency:.1f} Hz' if self.dominant_frequency is not None else '-'
        return (f'{self.verdict}; max|e| {self.max_abs_error * 1e3:.2f} mm, IAE {self.indices["IAE"]:.4f}, '
                f'V at limit {100 * self.saturation:.1f} %, error power >= {self.cutoff_frequency:.3g} Hz '
                f'{100 * self.hf_power_fraction:.1f} % ({self.hf_rms * 1e3:.3f} mm rms, peak {dom}; '
                f'{self._periods_text()}; {self.oscillation_test} test)')

    def _periods_text(self) -> str:
        if not self.periods_above:
            return 'no oscillation band'
        return 'periods >= threshold per stroke ' + ', '.join(
            f'{k[:3]} {v:.1f}' for k, v in self.periods_above.items()) + f' of {self.stroke_periods:.1f}'

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (SI units; arrays left out, non-finite numbers as null)."""
        out = {f.name: _finite(getattr(self, f.name)) for f in dataclasses.fields(self)
               if f.name not in ('t', 'error', 'voltage', 'settle_time')}
        out['settle_time'] = self.settle_time
        out['verdict'] = self.verdict
        return out


def _finite(v: Any) -> Any:
    """``v`` with non-finite floats (also inside dicts) replaced by None."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


#: Order of the causal Butterworth high-pass used for the envelope (a brick-wall FFT filter would smear
#: the sharp error spike at each bottom reversal backwards in time, into the late part of the previous stroke).
HIGHPASS_ORDER = 4


def _spectrum_split(e: np.ndarray, dt: float, cutoff: float) -> tuple[float, float, float | None]:
    """(power share >= cutoff, rms of the spectral content >= cutoff, peak frequency >= cutoff) of a record."""
    spec = np.fft.rfft(e)
    freqs = np.fft.rfftfreq(e.size, dt)
    power = np.abs(spec) ** 2
    total = float(power[1:].sum())
    hi = freqs >= cutoff
    hf = float(power[hi].sum())
    dom = float(freqs[hi][int(np.argmax(power[hi]))]) if hi.any() and hf > 0.0 else None
    spec[~hi] = 0.0
    rms = float(np.sqrt(np.mean(np.fft.irfft(spec, e.size) ** 2)))
    return (hf / total if total > 0.0 else 0.0), rms, dom


def _highpass(e: np.ndarray, dt: float, cutoff: float, warmup: int) -> np.ndarray:
    """Causal Butterworth high-pass of ``e``; the filter is run in on the record's last ``warmup`` samples
    (its periodic continuation when the record is whole demand cycles)."""
    from scipy.signal import butter, sosfilt
    nyq = 0.5 / dt
    if cutoff >= nyq:
        return np.zeros_like(e)
    sos = butter(HIGHPASS_ORDER, cutoff, btype='highpass', fs=1.0 / dt, output='sos')
    w = min(max(warmup, 0), e.size)
    return sosfilt(sos, np.concatenate([e[e.size - w:], e]))[w:]


def envelope(high: np.ndarray, window: int) -> np.ndarray:
    """Centred sliding rms of ``high`` over ``window`` samples (edges use the samples available)."""
    w = max(1, int(window))
    sq = np.concatenate([[0.0], np.cumsum(high * high)])
    n = high.size
    lo = np.clip(np.arange(n) - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    return np.sqrt((sq[hi] - sq[lo]) / np.maximum(hi - lo, 1))


def oscillation_metrics(error: np.ndarray, dt: float, frequency: float, amplitude: float,
                        thresholds: Thresholds = DEFAULT_THRESHOLDS, phase0: float = 0.0) -> dict[str, Any]:
    """Oscillation measures of a tracking-error record (module docstring).

    Parameters
    ----------
    error : ndarray
        e [m] sampled every ``dt`` [s]; best a whole number of demand cycles.
    frequency, amplitude : float
        Demand f [Hz] and a [m].
    phase0 : float
        Demand phase t f (mod 1) of the first sample (0: the record starts at y_d = 0, the
        start of an extension stroke).

    Returns
    -------
    dict
        cutoff_frequency f_c [Hz]; hf_power_fraction; hf_rms [m]; dominant_frequency f_o [Hz] or None;
        stroke_periods (periods of f_o per stroke); periods_above {'extension', 'retraction'}
        (periods of f_o per stroke with the envelope >= osc_rms_fraction a); test; oscillating (bool).
    """
    th = thresholds
    e = np.asarray(error, dtype=float)
    if e.ndim != 1 or e.size < 4:
        raise ConfigError(f'oscillation_metrics: need a 1-D error record of >= 4 samples, got shape {e.shape}')
    if not (dt > 0.0 and frequency > 0.0 and amplitude > 0.0):
        raise ConfigError(f'oscillation_metrics: dt, frequency and amplitude must be > 0 '
                          f'(got {dt!r}, {frequency!r}, {amplitude!r})')
    e = e - e.mean()
    cutoff = max(th.osc_min_frequency, th.osc_low_harmonics * frequency)
    frac, rms, dom = _spectrum_split(e, dt, cutoff)
    level = th.osc_rms_fraction * amplitude
    if dom is None:
        return {'cutoff_frequency': cutoff, 'hf_power_fraction': frac, 'hf_rms': rms, 'dominant_frequency': None,
                'stroke_periods': 0.0, 'periods_above': {}, 'test': 'none', 'oscillating': False}
    high = _highpass(e, dt, cutoff, int(round(1.0 / (frequency * dt))))
    env = envelope(high, int(round(th.osc_envelope_periods / (dom * dt))))
    phase = (phase0 + np.arange(e.size) * dt * frequency) % 1.0
    strokes = e.size * dt * frequency                 # scored cycles = strokes per direction
    above = env >= level
    periods = {'extension': float(np.sum(above & (phase < 0.5)) * dt * dom / strokes),
               'retraction': float(np.sum(above & (phase >= 0.5)) * dt * dom / strokes)}
    stroke_periods = dom / (2.0 * frequency)
    if stroke_periods >= th.osc_stroke_periods:
        test = 'period count'
        oscillating = frac >= th.osc_power_fraction and max(periods.values()) >= th.osc_min_cycles
    else:
        test = 'power share'
        oscillating = frac >= th.osc_power_fraction_short and rms >= level
    return {'cutoff_frequency': cutoff, 'hf_power_fraction': frac, 'hf_rms': rms, 'dominant_frequency': dom,
            'stroke_periods': stroke_periods, 'periods_above': periods, 'test': test,
            'oscillating': bool(oscillating)}


def classify_run(run, thresholds: Thresholds = DEFAULT_THRESHOLDS, *, wall_time: float = float('nan')
                 ) -> ClosedLoopResult:
    """Classify a :class:`~ehas_bringup.analysis.run_data.RunData` (module docstring)."""
    th = thresholds
    rig = run.rig
    act = rig.actuators[0]
    dt = rig.timing.tick
    amp, freq = rig.demand.amplitude, rig.demand.frequency
    if amp <= 0.0:
        raise ConfigError('closed-loop check: the demand amplitude must be > 0')
    vmax = act.plant.valve.max_voltage
    stroke = act.plant.cylinder.stroke
    plimit = th.pressure_limit if th.pressure_limit is not None else act.effects.relief_pressure_vd
    n = len(run)
    skip = int(round(th.settle_cycles / freq / dt))
    if n - skip < 4:
        raise ConfigError(f'closed-loop check: {n} ticks leave nothing to score after {th.settle_cycles:g} '
                          f'settle cycles; run more cycles')
    e_all, v_all = run['error'], run['voltage']
    e, v = e_all[skip:], v_all[skip:]
    bound = th.error_bound_fraction * amp
    y, yd = run['true_y'], run['yd']
    at_low, at_high = y <= 0.0, y >= stroke
    strikes = int(np.sum(at_low & (yd > bound)) + np.sum(at_high & (yd < stroke - bound)))
    pc, pr = run['true_pc'], run['true_pr']
    pmax = float(max(pc.max(), pr.max()))
    pmin = float(min(pc.min(), pr.min()))
    max_e = float(np.max(np.abs(e_all)))
    bounded = bool(np.isfinite(max_e) and max_e <= bound and strikes == 0 and pmax <= plimit)
    osc = oscillation_metrics(e, dt, freq, amp, th, phase0=(skip * dt * freq) % 1.0)
    sat = float(np.mean(np.abs(v) >= vmax * (1.0 - _SAT_RTOL)))
    idx = tracking_indices(e, run['coil'][skip:], dt, amp, vmax)
    return ClosedLoopResult(
        controller=rig.controller.type, kp=float(rig.controller.gains.kp), ki=float(rig.controller.gains.ki),
        frequency=float(freq), amplitude=float(amp), cycles=float(rig.demand.cycles),
        scored_cycles=float((n - skip) * dt * freq), bounded=bounded, oscillating=osc['oscillating'],
        saturating=bool(sat >= th.saturation_fraction), failure=None, max_abs_error=max_e, indices=idx,
        saturation=sat, hf_power_fraction=osc['hf_power_fraction'], cutoff_frequency=osc['cutoff_frequency'],
        hf_rms=osc['hf_rms'], dominant_frequency=osc['dominant_frequency'], stroke_periods=osc['stroke_periods'],
        periods_above=osc['periods_above'], oscillation_test=osc['test'],
        stop_strikes=strikes, stop_contact=float(np.mean(at_low | at_high)), max_chamber_pressure=pmax,
        min_chamber_pressure=pmin, pressure_limit=float(plimit), wall_time=float(wall_time),
        settle_time=skip * dt, t=run['t'], error=e_all, voltage=v_all)


def with_effects(rig: Rig, effects: dict[str, float] | None) -> Rig:
    """Copy of ``rig`` with RigEffects fields of every actuator replaced (``Rig.with_effects``)."""
    return rig.with_effects(**(effects or {}))


def closed_loop_check(rig: Rig, controller: str, kp: float, ki: float, frequency: float, cycles: float = 3.0,
                      thresholds: Thresholds = DEFAULT_THRESHOLDS, *, effects: dict[str, float] | None = None,
                      amplitude: float | None = None) -> ClosedLoopResult:
    """Simulate ``cycles`` demand cycles at ``frequency`` [Hz] with the controller and gains, and classify.

    The rig is ``rig.with_options(controller=..., kp=..., ki=..., frequency=..., cycles=...)`` as
    ``ehas sim`` builds it, with ``effects`` (RigEffects overrides) applied. A run the simulator stops
    (non-finite state) is returned as unbounded with ``failure`` set.
    """
    if cycles <= thresholds.settle_cycles:
        raise ConfigError(f'closed-loop check: cycles = {cycles:g} must exceed settle_cycles = '
                          f'{thresholds.settle_cycles:g}')
    r = with_effects(rig, effects).with_options(controller=controller, kp=kp, ki=ki, frequency=frequency,
                                                cycles=cycles, amplitude=amplitude)
    started = time.perf_counter()
    try:
        run = simulate(r)
    except SimulationError as exc:
        act = r.actuators[0]
        nan = float('nan')
        plimit = thresholds.pressure_limit if thresholds.pressure_limit is not None else act.effects.relief_pressure_vd
        return ClosedLoopResult(
            controller=controller, kp=float(kp), ki=float(ki), frequency=float(frequency),
            amplitude=float(r.demand.amplitude), cycles=float(cycles), scored_cycles=0.0, bounded=False,
            oscillating=False, saturating=False, failure=str(exc), max_abs_error=float('inf'),
            indices={k: nan for k in ('IAE', 'ISCE', 'IADE', 'IADCE', 'RMSE')}, saturation=nan,
            hf_power_fraction=nan, cutoff_frequency=nan, hf_rms=nan, dominant_frequency=None, stroke_periods=nan,
            periods_above={}, oscillation_test='none',
            stop_strikes=0, stop_contact=nan, max_chamber_pressure=nan, min_chamber_pressure=nan,
            pressure_limit=float(plimit), wall_time=time.perf_counter() - started)
    return classify_run(run, thresholds, wall_time=time.perf_counter() - started)


def sweep_closed_loop(rig: Rig, controller: str, kp: float, ki: float, freqs: Sequence[float],
                      cycles: float = 3.0, thresholds: Thresholds = DEFAULT_THRESHOLDS, **kwargs
                      ) -> list[ClosedLoopResult]:
    """:func:`closed_loop_check` at each frequency of ``freqs`` [Hz]."""
    return [closed_loop_check(rig, controller, kp, ki, f, cycles, thresholds, **kwargs) for f in freqs]


def agreement(criterion_stable: bool, closed_loop: ClosedLoopResult) -> dict[str, Any]:
    """Compare the criterion's verdict with the simulation at one frequency.

    ``verdict`` is 'agree (stable)', 'agree (unstable)', 'conservative' (criterion fails, the run stays
    bounded without sustained oscillation) or 'optimistic' (criterion holds, the run oscillates or
    diverges).
    """
    unstable = closed_loop.unstable
    stable = bool(criterion_stable)
    if stable and not unstable:
        verdict = 'agree (stable)'
    elif not stable and unstable:
        verdict = 'agree (unstable)'
    elif not stable:
        verdict = 'conservative'
    else:
        verdict = 'optimistic'
    return {'criterion_stable': stable, 'simulation_bounded': closed_loop.bounded,
            'simulation_oscillating': closed_loop.oscillating, 'simulation_saturating': closed_loop.saturating,
            'agree': verdict.startswith('agree'), 'conservative': verdict == 'conservative',
            'optimistic': verdict == 'optimistic', 'verdict': verdict}


def overall_agreement(freqs: Sequence[float], per_frequency: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Summary of :func:`agreement` over a sweep."""
    cons = [float(f) for f, a in zip(freqs, per_frequency) if a['conservative']]
    opt = [float(f) for f, a in zip(freqs, per_frequency) if a['optimistic']]
    return {'agree': all(a['agree'] for a in per_frequency), 'conservative': bool(cons),
            'conservative_at_hz': cons, 'optimistic': bool(opt), 'optimistic_at_hz': opt,
            'per_frequency': [dict(a, frequency=float(f)) for f, a in zip(freqs, per_frequency)]}


def plot_closed_loop(results: Sequence[ClosedLoopResult], path) -> str:
    """Tracking error [mm] and valve command [V] vs time, one row per run; the settle cycles shaded."""
    if not results:
        raise ConfigError('plot_closed_loop: results is empty')
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(10.0, 2.2 * len(results)), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(results), 2, squeeze=False)
    for (ax_e, ax_v), r in zip(axes, results):
        title = f'{r.controller.upper()} K$_P$={r.kp:g}, K$_I$={r.ki:g}, {r.frequency:g} Hz: {r.verdict}'
        if r.t.size:
            ax_e.plot(r.t, r.error * 1e3, lw=0.6)
            ax_v.plot(r.t, r.voltage, lw=0.6, color='C1')
            for ax in (ax_e, ax_v):
                ax.axvspan(0.0, r.settle_time, color='0.9', lw=0)
                ax.set_xlim(0.0, float(r.t[-1]))
        ax_e.set_ylabel('error [mm]')
        ax_v.set_ylabel('valve command [V]')
        ax_e.set_title(title, fontsize=8)
        for ax in (ax_e, ax_v):
            ax.set_xlabel('t [s]')
            ax.grid(True, lw=0.3)
    fig.savefig(str(path), dpi=100)
    return str(path)

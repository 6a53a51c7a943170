"""Condition monitoring from the controller's own signals (thesis §4.6; issue 4). No rclpy.

Idea (thesis): with a healthy feedforward the feedback voltage v_b stays small and
repeats cycle after cycle; when the rig ages away from the feedforward's model the
feedback has to supply the difference, and *where in the cycle* the extra feedback
appears points to the cause.

Algorithm (:class:`ConditionMonitor`), fed once per tick with the demand phase
phi in [0, 1) (:func:`demand_phase`) and the tick's :class:`VoltageCommand`:

1. Per cycle (a cycle ends when phi wraps), the mean v_b and the mean |e| in each
   of ``bins`` equal bins of phi.
2. The first ``skip_cycles`` cycles (start-up from rest) are ignored; the next
   ``baseline_cycles`` give the baseline: per-bin mean v_b, mean |e|, and the RMS
   over the cycle of the total (unsaturated) voltage, V_rms.
3. Each later cycle: d_b = v_b(bin) - baseline(bin); ``score`` = RMS_b(d_b) / V_rms,
   the change of the feedback as a fraction of the voltage the cycle needs.
4. Level: WARN after ``consecutive`` cycles in a row with score >= ``warn``; ERROR
   after ``consecutive`` cycles in a row with score >= ``error`` *and* a WARN
   already raised (so a fault escalates OK -> WARN -> ERROR, one step per cycle
   at most). Back to OK as soon as a cycle scores below ``warn``.
5. ``likely_cause`` from the shape of d (only at WARN or ERROR):

   * ``offset_share`` = mean_b(d)^2 / mean_b(d^2), the share of the deviation
     energy in its cycle mean (1: the same offset in every bin; 0: no net offset).
   * offset-dominated (``offset_share`` >= ``offset_threshold``, checked first): **piston clearance**,
     "piston clearance: cross-port flow past the piston (c_lc up)". A laminar leak
     c_lc (P_c - P_r) across the piston (4.7j,k) flows all cycle long, and the valve
     can only make it up with a bias flow, i.e. a same-sign voltage offset in every
     bin, like a holding voltage. Its sign follows P_c - P_r: a leak out of the cap
     (P_c > P_r) must be made up by extension flow, a positive offset (positive
     voltage extends, (2.4c,e)). The chambers are not measured on this rig, so the
     rule takes the sign of the cycle mean of the feedforward's own estimates
     P_cf - P_rf (``pressure_difference``; the OSFF/CFF models compute them, PI
     has none): offset signed like it -> piston clearance; signed against it ->
     **leakage growth** (valve wear; at low frequency the larger valve leakage
     also shows as an offset, of the other sign: measured at 0.5 Hz OSFFPI);
     |P_cf - P_rf| below ``sign_pressure`` (PI) -> "piston clearance or valve
     leakage" (cannot tell). Valve leakage at 1-2 Hz, valve gain and friction
     changes change sign with the motion: at 1 Hz their flagged cycles have offset
     shares of 0.002-0.03, c_lc steps of 1e-11..1e-10 0.90-0.96 (docs/assumptions.md).
   * ``reversal_share`` = share of sum(d_b^2) in the bins within
     ``reversal_window`` cycles after a velocity reversal (phi = 0 and 0.5 for the
     demand a(1 - cos 2 pi f t)); uniform spreading gives about 2 window.
   * otherwise, reversal-dominated (share >= ``reversal_threshold``) with d in those bins
     signed like the leakage compensation of the half-cycle just ended
     (negative after phi = 0, positive after phi = 0.5: the PI still pushes in the
     old direction): **leakage growth**, "valve wear or opened clearance (c_lA/c_lB up)".
   * reversal-dominated with the opposite sign (extra push into the new
     direction: a breakaway): **friction rise**, "seal friction or clogged clearance".
   * otherwise, d correlated positively with the demand velocity
     sin(2 pi phi) above 0.3 (more voltage where the flow is large): **valve coefficient
     loss**, "valve wear reducing the metering gain (c_v down)"; negatively:
     below -0.3 "valve gain above the model"; else "unclassified".

Limits (measured on ``single_cylinder`` OSFFPI 1 Hz; docs/assumptions.md): the rule
is a heuristic calibrated on that rig and demand; the PI's lag shifts the
deviation by ~1-2 bins; friction changes of the size of the rig's F_c barely move
v_b (a 2x F_c/F_s step scores ~0.002, far below ``warn``) so seal friction is only
named when it dominates; any steady bias (a valve null shift, a constant external
load; neither emulated) would look like piston clearance or valve leakage, by its
sign; simultaneous causes are named by whichever dominates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ['ConditionStatus', 'ConditionMonitor', 'demand_phase', 'OK', 'WARN', 'ERROR', 'LEVEL_NAMES']

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')


def demand_phase(demand: tuple[float, float, float, float], amplitude: float, frequency: float) -> float:
    """Phase phi in [0, 1) of the demand y_d = a (1 - cos 2 pi f t) from (y_d, y_d'), clock-free."""
    w = 2.0 * math.pi * frequency
    s = demand[1] / (amplitude * w) if amplitude > 0 else 0.0
    c = 1.0 - demand[0] / amplitude if amplitude > 0 else 1.0
    ph = math.atan2(s, c) / (2.0 * math.pi)
    if ph < 0.0:
        ph += 1.0
    return 0.0 if ph >= 1.0 - 1e-9 else ph   # t = k T lands on 0, not on 1 - eps


@dataclass(frozen=True)
class ConditionStatus:
    """The verdict after one completed cycle."""

    cycle: int                 # index of the completed cycle (0 = the first, from rest)
    t: float                   # time of the tick that closed it [s]
    state: str                 # 'skip' (start-up), 'baseline', or 'monitor'
    level: int                 # OK / WARN / ERROR
    score: float               # RMS_b(v_b - baseline) / V_rms of the baseline (0 before monitoring)
    error_ratio: float         # mean |e| of the cycle / baseline mean |e| (1 healthy)
    reversal_share: float      # share of the deviation energy just after reversals
    offset_share: float        # mean_b(d)^2 / mean_b(d^2): share of the deviation in its cycle mean
    pressure_difference: float  # cycle mean of the feedforward's P_cf - P_rf [Pa] (0 without feedforward)
    velocity_corr: float       # correlation of the deviation with sin(2 pi phi)
    likely_cause: str          # '' when OK
    transition: bool           # the level changed with this cycle

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES[self.level]

    def message(self) -> str:
        if self.state != 'monitor':
            return f'cycle {self.cycle}: {self.state}'
        text = f'cycle {self.cycle}: feedback deviation {self.score:.3f} of the cycle voltage'
        return text + (f'; likely cause: {self.likely_cause}' if self.likely_cause else '')


@dataclass
class ConditionMonitor:
    """Per-phase-bin feedback baseline and its per-cycle deviation (see the module doc)."""

    bins: int = 20
    skip_cycles: int = 1
    baseline_cycles: int = 2
    warn: float = 0.05
    error: float = 0.15
    consecutive: int = 2
    reversal_window: float = 0.15
    reversal_threshold: float = 0.4
    offset_threshold: float = 0.6
    sign_pressure: float = 1.0e5   # Pa: |mean P_cf - P_rf| needed to read the sign of a cross-port leak [A]
    history: list[ConditionStatus] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if self.bins < 4 or self.baseline_cycles < 1 or self.consecutive < 1 or not 0 < self.warn <= self.error:
            raise ValueError('ConditionMonitor: need bins >= 4, baseline_cycles >= 1, consecutive >= 1, '
                             '0 < warn <= error')
        self.reset()

    def reset(self) -> None:
        self.history.clear()
        self.cycle = 0
        self.level = OK
        self._last_phase = -1.0
        self._n_warn = 0
        self._n_error = 0
        self._base_vb = [0.0] * self.bins
        self._base_e = 0.0
        self._base_vsq = 0.0
        self._n_base = 0
        self._new_cycle()

    def _new_cycle(self) -> None:
        self._sum_vb = [0.0] * self.bins
        self._cnt = [0] * self.bins
        self._sum_e = 0.0
        self._sum_vsq = 0.0
        self._sum_dp = 0.0
        self._n_dp = 0
        self._n = 0

    @property
    def baseline_ready(self) -> bool:
        return self._n_base >= self.baseline_cycles

    def update(self, t: float, phase: float, cmd) -> ConditionStatus | None:
        """Feed one tick; returns the :class:`ConditionStatus` of a cycle that just ended, else None."""
        status = None
        if self._last_phase >= 0.0 and phase < self._last_phase - 0.5 and self._n:
            status = self._close(t)
        self._last_phase = phase
        b = min(int(phase * self.bins), self.bins - 1)
        self._sum_vb[b] += cmd.v_b
        self._cnt[b] += 1
        self._sum_e += abs(cmd.error)
        self._sum_vsq += cmd.unsaturated * cmd.unsaturated
        dp = getattr(cmd, 'p_cap_est', 0.0) - getattr(cmd, 'p_rod_est', 0.0)
        if math.isfinite(dp):
            self._sum_dp += dp
            self._n_dp += 1
        self._n += 1
        return status

    def discard_cycle(self) -> None:
        """Drop the cycle in progress (its ticks so far) after a gap in the feed (the plant stopped): the
        next wrap of the phase then closes a partial cycle, which is skipped (not every bin has samples)."""
        self._new_cycle()
        self._last_phase = -1.0

    def finish(self, t: float) -> ConditionStatus | None:
        """End of the run: close the last cycle if every bin has samples (a run of whole cycles never wraps)."""
        if self._n and all(self._cnt):
            return self._close(t)
        return None

    def _close(self, t: float) -> ConditionStatus:
        nb = self.bins
        vb = [self._sum_vb[i] / self._cnt[i] if self._cnt[i] else 0.0 for i in range(nb)]
        e_mean = self._sum_e / self._n
        vsq = self._sum_vsq / self._n
        cyc = self.cycle
        prev = self.level
        if cyc < self.skip_cycles or not all(self._cnt):
            st = ConditionStatus(cyc, t, 'skip', OK, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, '', False)
        elif not self.baseline_ready:
            k = self._n_base
            self._base_vb = [(self._base_vb[i] * k + vb[i]) / (k + 1) for i in range(nb)]
            self._base_e = (self._base_e * k + e_mean) / (k + 1)
            self._base_vsq = (self._base_vsq * k + vsq) / (k + 1)
            self._n_base += 1
            st = ConditionStatus(cyc, t, 'baseline', OK, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, '', False)
        else:
            st = self._judge(cyc, t, vb, e_mean, prev)
        self.history.append(st)
        self.cycle += 1
        self._new_cycle()
        return st

    def _judge(self, cyc: int, t: float, vb: list[float], e_mean: float, prev: int) -> ConditionStatus:
        nb = self.bins
        d = [vb[i] - self._base_vb[i] for i in range(nb)]
        energy = sum(x * x for x in d)
        v_rms = math.sqrt(self._base_vsq) if self._base_vsq > 0 else 1.0
        score = math.sqrt(energy / nb) / v_rms
        centres = [(i + 0.5) / nb for i in range(nb)]
        after0 = [i for i, c in enumerate(centres) if c < self.reversal_window]
        after_half = [i for i, c in enumerate(centres) if 0.5 <= c < 0.5 + self.reversal_window]
        rev_energy = sum(d[i] ** 2 for i in after0 + after_half)
        share = rev_energy / energy if energy > 0 else 0.0
        mean_d = sum(d) / nb
        dp = self._sum_dp / self._n_dp if self._n_dp else 0.0
        offset = mean_d * mean_d * nb / energy if energy > 0 else 0.0
        sv = [math.sin(2.0 * math.pi * c) for c in centres]
        norm = math.sqrt(energy * sum(s * s for s in sv))
        corr = sum(a * b for a, b in zip(d, sv)) / norm if norm > 0 else 0.0
        self._n_warn = self._n_warn + 1 if score >= self.warn else 0
        self._n_error = self._n_error + 1 if score >= self.error else 0
        if self._n_error >= self.consecutive and prev >= WARN:
            level = ERROR
        elif self._n_warn >= self.consecutive:
            level = WARN
        else:
            level = OK
        cause = ''
        if level >= WARN:
            if offset >= self.offset_threshold:
                # a leak across the piston needs a steady bias flow through the valve all cycle long,
                # extending (positive) when it drains the cap (P_c > P_r)
                if abs(dp) < self.sign_pressure:
                    cause = 'piston clearance or valve leakage: steady bias flow (c_lc or c_lA/c_lB up)'
                elif (mean_d > 0) == (dp > 0):
                    cause = 'piston clearance: cross-port flow past the piston (c_lc up)'
                else:
                    cause = 'leakage growth: valve wear or opened clearance (c_lA/c_lB up)'
            elif share >= self.reversal_threshold:
                # leakage: the PI still pushes in the direction of the half-cycle just ended
                signed = -sum(d[i] for i in after0) + sum(d[i] for i in after_half)
                cause = ('leakage growth: valve wear or opened clearance (c_lA/c_lB up)' if signed > 0 else
                         'friction rise: seal friction or clogged clearance (F_c/F_s up)')
            elif corr > 0.3:
                cause = 'valve coefficient loss: valve wear reducing the metering gain (c_v down)'
            elif corr < -0.3:
                cause = 'valve gain above the model (c_v up)'
            else:
                cause = 'unclassified feedback growth'
        self.level = level
        e_ratio = e_mean / self._base_e if self._base_e > 0 else 1.0
        return ConditionStatus(cyc, t, 'monitor', level, score, e_ratio, share, offset, dp, corr, cause,
                               level != prev)

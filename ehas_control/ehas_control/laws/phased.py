"""Per-phase control laws of a plan with phases (the quadruped; manipulators spec 3.5, 4.2, 4.5, 8). No rclpy.

The plan labels every phase 'pid' (the initialization ramp and the hold, spec 4.5: "the initialization
ramp runs in PID mode") or 'selected' (``controller.type``, PID or OSFFPID). Section
``controller.phase_modes`` (:class:`ehas_plant.rig.description.PhaseModes`) turns the labels into one law per valve
and phase:

* transverse (roll) valves: PID in every phase with ``transverse_gains`` (spec 3.5: "PID only, always";
  gains not stated, [A] the quadruped's PID set), unless ``transverse_law: selected``;
* lower and upper valves: in a 'pid' phase PID (``ramp_law: pid`` [T]) with the gains of the current run
  (``ramp_gains: current_run``, spec 3.5 [T]: "PID only, with the gains of the current run") or
  ``gain_sets.pid``; in a 'selected' phase the selected law with its own gains (``Rig.controller_for``).

:func:`valve_segments` gives each valve's laws as (start time, settings) segments; a valve with one
segment runs a plain controller (:func:`make_valve_controller`), one with several a
:class:`PhasedController`, which switches at the first tick k with k >= round(t_switch / dt). The
switch is by tick index, not by time, so the offline simulator (``k``) and the controller node
(``stamp // tick``) switch on the same tick and a lockstep run equals the simulator sample for sample.

Handover at a switch on tick k (``handover``), with the new law's feedback first given the old law's
memories of tick k-1 (previous error, filtered derivative, first-tick flag; so its derivative term has
no kick):

* 'bumpless' [A] (default): both laws are evaluated on tick k's inputs; the new law's integral is
  back-calculated so that its voltage at tick k equals the old law's,
  ``K_I,new I_new = K_I,old I_old + (K_P,old - K_P,new) e_k + (K_D,old - K_D,new) d_k - s_V^-1 V_ff,new``
  in effect (computed as I_new += (v_b,target - v_b,new) / (s_V K_I,new) with v_b,target = V_old -
  V_ff,new). The feedforward of the new law enters at its full value on tick k (it is a function of the
  demand, spec 3.4, with no state to hand over) and the integrator absorbs its step: the command is
  continuous, the parts (V_f0, v_l, v_f, v_b) are the new law's. The integral then relaxes at the new
  law's K_I. With K_I,new = 0 nothing can absorb the step: the state is carried as in 'carry'; with the
  'filtered' feedback form the integrator clamp can leave a residual step (both reported by
  :attr:`PhasedController.handovers`).
* 'carry': the integral is copied as it is (int e dt); the voltage steps by the feedforward and by the
  gains' difference.
"""
from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

from ehas_plant.errors import ConfigError

from .controllers import VoltageCommand, make_controller

__all__ = ['valve_segments', 'make_valve_controller', 'PhasedController', 'Handover', 'is_transverse']

_new = tuple.__new__


def is_transverse(actuator_name: str) -> bool:
    """A quadruped's transverse (roll) valve (``transverse_<j>``, ehas_kinematics.quadruped.ACTUATOR_NAMES)."""
    return actuator_name.startswith('transverse')


def valve_segments(rig, actuator, phases) -> list[tuple[float, object]]:
    """The laws of one valve over a plan's ``phases`` ((t0 [s], 'pid' | 'selected'), in time order):
    [(t_start, ControllerSettings), ...], consecutive equal settings merged (module doc)."""
    sel = rig.controller_for(actuator)
    pm = rig.controller.phase_modes
    if pm is None:
        return [(0.0, sel)]
    if is_transverse(actuator.name) and pm.transverse_law == 'pid':
        return [(0.0, replace(sel, type='pid', gains=pm.transverse_gains))]
    ramp = sel
    if pm.ramp_law == 'pid':
        gains = sel.gains
        if pm.ramp_gains == 'pid_set':
            sets = rig.controller.gain_sets
            if sets is None or sets.pid is None:
                raise ConfigError("parameter 'controller.phase_modes.ramp_gains' = 'pid_set' needs a "
                                  "'controller.gain_sets.pid' entry")
            gains = sets.pid
        ramp = replace(sel, type='pid', gains=gains)
    out: list[tuple[float, object]] = []
    for t0, kind in phases:
        if kind not in ('pid', 'selected'):
            raise ConfigError(f"plan phase controller label {kind!r}; valid are ['pid', 'selected']")
        st = ramp if kind == 'pid' else sel
        if not out or out[-1][1] != st:
            out.append((float(t0), st))
    return out


class Handover(NamedTuple):
    """One law switch: the tick, the laws, and the voltage step left at it [V] (0 when bumpless)."""

    tick: int
    old: str
    new: str
    step: float


class PhasedController:
    """Several controllers of one valve, each from its start tick on (module doc). ``select(k)`` before
    ``update`` on tick k; the protocol of :class:`ehas_control.laws.controllers.ValveController` otherwise."""

    def __init__(self, segments: list[tuple[int, object]], handover: str = 'bumpless') -> None:
        if not segments or segments[0][0] != 0:
            raise ConfigError('a phased controller needs a law from tick 0')
        if handover not in ('bumpless', 'carry'):
            raise ConfigError(f"controller.phase_modes.handover = {handover!r}; valid are ['bumpless', 'carry']")
        self.starts = [int(k) for k, _ in segments]
        self.controllers = [c for _, c in segments]
        self.handover = handover
        self.handovers: list[Handover] = []
        self._i = 0
        self._pending = False
        self._tick = 0

    @property
    def active(self):
        """The controller of the current segment."""
        return self.controllers[self._i]

    @property
    def type(self) -> str:
        return self.active.type

    @property
    def max_voltage(self) -> float:
        return self.active.max_voltage

    @property
    def gains(self):
        return self.active.gains

    def set_gains(self, kp: float, ki: float, kd: float = 0.0) -> None:
        """Live gains (the run's): every segment's controller (each validates them)."""
        for c in self.controllers:
            c.set_gains(kp, ki, kd)

    def reset(self) -> None:
        """Back to the first segment's law, every controller reset."""
        for c in self.controllers:
            c.reset()
        self._i = 0
        self._pending = False
        self.handovers.clear()

    def select(self, k: int) -> None:
        """Tick k is next: the law of the segment holding k (the handover happens in :meth:`update`)."""
        self._tick = k
        if self._i + 1 < len(self.starts) and k >= self.starts[self._i + 1]:
            self._pending = True

    def update(self, demand, y_measured) -> VoltageCommand:
        if not self._pending:
            return self.controllers[self._i].update(demand, y_measured)
        old = self.controllers[self._i]
        j = self._i + 1
        while j + 1 < len(self.starts) and self._tick >= self.starts[j + 1]:
            j += 1
        new = self.controllers[j]
        fo, fn = old.feedback, new.feedback
        memory = (fo.error, fo.integral, fo.derivative, fo._first)
        cmd_old = old.update(demand, y_measured)
        fn.error, fn.integral, fn.derivative, fn._first = memory
        cmd = new.update(demand, y_measured)
        self._i, self._pending = j, False
        ki = fn.gains[1]
        if self.handover == 'bumpless' and ki > 0.0:
            ff = cmd.v_f0 + cmd.v_fl + cmd.v_fbeta
            target_vb = cmd_old.unsaturated - ff
            fn.integral += (target_vb - cmd.v_b) / (new.polarity * ki)
            # the filtered form clamps |K_I I| (spec 3.5): re-apply it, and report what it leaves
            clamp = getattr(fn, 'integrator_clamp', None)
            if clamp is not None:
                bound = clamp / ki
                fn.integral = min(max(fn.integral, -bound), bound)
            kp, _, kd = fn.gains
            vb = new.polarity * (kp * cmd.error + ki * fn.integral + kd * fn.derivative)   # as pid_kernel sums it
            unsat = ff + vb
            v = min(max(unsat, -new.max_voltage), new.max_voltage)
            cmd = _new(VoltageCommand, (v, unsat, cmd.v_f0, cmd.v_fl, cmd.v_fbeta, vb, cmd.error, cmd.p_pump_est,
                                        cmd.p_cap_est, cmd.p_rod_est))
        self.handovers.append(Handover(self._tick, old.type, new.type, cmd.unsaturated - cmd_old.unsaturated))
        return cmd


def make_valve_controller(rig, actuator, phases, dt: float, holding=None):
    """The controller of one valve over a plan's ``phases`` ((t0, label) pairs; [(0, 'selected')] for a rig
    without phases): a plain controller when the valve has one law, else a :class:`PhasedController`
    switching at tick round(t0 / dt).

    With ``rig.controller.integral_start == 'holding'`` [A] the law of tick 0 starts holding the valve's rest
    voltage (:meth:`~ehas_control.laws.controllers.ValveController.start_holding`): ``holding`` the plant's
    ``holding_voltage`` (one per actuator, rig order) where the caller has built the plant, else it is solved
    here from the same rig (:func:`ehas_plant.physics.plant.rest_holding_voltages`)."""
    segs = valve_segments(rig, actuator, phases)
    built = [(int(round(t0 / dt)), make_controller(st, rig.controller_model(actuator, st.type), dt))
             for t0, st in segs]
    if rig.controller.integral_start == 'holding':
        if holding is None:
            from ehas_plant.physics.plant import rest_holding_voltages
            holding = rest_holding_voltages(rig)
        index = [a.name for a in rig.actuators].index(actuator.name)
        built[0][1].start_holding(float(holding[index]))
    if len(built) == 1:
        return built[0][1]
    pm = rig.controller.phase_modes
    return PhasedController(built, pm.handover if pm is not None else 'bumpless')

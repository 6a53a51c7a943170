"""Offline parameter identification of the feedforward models (thesis sec. 3.5, spec section 3).

The thesis identifies the unknown parameters of each feedforward model by a
real-coded genetic algorithm (RCGA) that fits an open-loop simulation of the
plant model to a recorded PI-only run:

* experiment: PI control only (K_P = 180 V/m, K_I = 100 V/(m s)), demand (3.12a)
  with a = 20 mm, f = 1.5 Hz; logged: the measured piston position y(t) and the
  valve voltage V(t) actually applied;
* simulation: the ch. 2 plant model with a candidate parameter vector p, driven
  open-loop by the recorded V(t);
* cost (3.12d): ``Is = integral_0^{nT} |y_p(t) - y(t)| dt`` over n = 3 cycles [m s];
* decision vectors (3.12b,c): CFF ``(F_s, F_c, v_s, sigma_v, V_0c, V_0r, Q_l0, Q_l1,
  a_l, P_ci, Q_c)``, OSFF ``(F_c, sigma_v, V_0c, V_0r, Q_c, P_ci)``, bounds of
  Tables 3.2/3.3 (:data:`CFF_PARAMETERS`, :data:`OSFF_PARAMETERS`, SI units);
* 50 independent RCGA runs; per-parameter mean and SD% (3.12e-g).

Identification model (what :class:`IdentificationProblem` simulates)
---------------------------------------------------------------------
States ``y, v, P_c, P_r``; input the recorded voltage, clamped to +-V_max and held
over each tick. Everything else as the emulated rig (``ehas_plant.physics.cylinder_plant``)
minus the rig effects the thesis model does not have:

* piston   m v' = P_c A_c - P_r A_r - (k y + F_s0) - F_f                         (2.1b)
* friction OSFF: F_c sgn(v) + sigma_v v (2.2b); CFF: Stribeck (2.2a). Stick [A]: a
  step that reverses v while |net force| <= breakaway (F_c, resp. F_s) ends at
  v = 0, and at v = 0 friction balances the net force up to breakaway (the
  fixed-step form of the rig's Karnopp stick)
* valve    no spool lag, no overlap: opening = V (2.4c-f); leakage OSFF orifice
  (2.3c,d), CFF bell (2.3a,b); physical leakage topology of spec 1.5; the orifice
  root is ``ehas_plant.physics.hydraulics.orifice`` (turbulent, laminar core below
  ``transition_pressure`` [A], a numerical regularisation of sqrt at zero drop)
* chambers (2.4a,b), pressures floored at 0, volumes at 2 % of V_0 (guard); the piston
  (cross-port) leak q_lc = c_lc (P_c - P_r), laminar, out of the cap chamber's rate (2.4a)
  and into the rod chamber's (2.4b) as in the plant (4.7j,k; spec manipulators 3.2). The
  catalogue's c_lc is 0 (Ch. 2/3 neglect it): the term then adds exactly 0.0 and the
  kernel's results are bit-identical to those without it (checked on 36 cost and
  trajectory arrays of both rigs, OSFF and CFF, RK4 and Euler)
* pump     algebraic VD pump (2.5a) coupled with the valve draw (2.5b,c): solved at
  every evaluation (Newton in the flow, warm-started; spec 1.7 option A)
* end stops at 0 and the stroke: inelastic (position clamped, velocity into the
  stop zeroed) [A] -- the rig's stiff spring-damper stop in the rigid limit
* start from rest at y = 0 with force-balanced chambers at the zero-flow pump
  pressure P_p0 of the candidate (spec 1.10, A23)

Integration (a choice, documented): classical RK4 with ``substeps`` steps per
tick (default 1, h = tick = 1 ms); ``method='euler'`` with ``substeps=100`` is the
thesis' ODE1 at 1e-5 s. Measured on the 1.5 Hz identification recordings of the
``single_cylinder_model`` and ``single_cylinder`` rigs, 40 random candidates in
the Table 3.2/3.3 bounds each: RK4 at 1 ms gives the Is of Euler at 1e-5 s to
< 0.3 % (test ``test_integrator_matches_thesis_euler`` asserts < 1 %). At the true
parameters of the model rig, where Is sits at the quantisation floor, it is 4 %
(1.9e-7 m s, a mean 0.1 um) above Euler's, because the stick at a velocity
reversal starts on the 1 ms grid (<= 9 um for a few ms); ``substeps=2`` gives
1.4 %. The local optimum of Is from the truth moves by < 1.2 % in every parameter
between h = 1 ms and h = 0.1 ms. RK4 is stable at 1 ms because the hydraulic mode
(~2200 rad/s) gives |h lambda| ~ 2.2 < 2.8, its imaginary-axis limit. Cost:
~0.5-1 ms of one core per candidate and recording (2000 ticks).

Time alignment: ``voltage[k]`` is held over [t_k, t_k+1) and ``y[k]`` is measured at
t_k before it is applied (the order of the simulator's tick and of the graph), so
``Is = dt * sum_k |y_model(t_k) - y[k]|`` (rectangle rule over n T / dt ticks).
A candidate whose simulation goes non-finite, or that holds a non-finite or
non-physical value (non-positive volume, pump parameter, mass...), costs ``inf``.

RCGA (``GASettings``; thesis sec. 3.5, spec RCGA table; [A] where not stated)
------------------------------------------------------------------------------
* population 10, generation 1 drawn uniformly in [p_l, p_u];
* roulette-wheel selection with replacement; the fitness rises as Is falls. Default
  map [A]: linear rank, N for the lowest Is down to 1 for the highest (0 for inf).
  The alternative ``fitness='inverse'`` uses 1/Is (scaled by the population
  minimum; ``fitness_exponent`` k gives Is^-k). 1/Is is scale-dependent: late in a
  run, and on real data whose Is floor is high (Fig. 3.5: 0.010-0.014 m s), the
  costs of a population differ by < 2x and 1/Is selects almost uniformly; on the
  model rig 50 runs with 1/Is ended with a median Is 1.6x that of the rank map;
* the 10 selected are shuffled into 5 pairs; a pair is crossed when a uniform
  random number exceeds 0.6 (probability 0.4) by BLX-alpha, alpha = 0.5: each
  parameter's interval [min, max] of the parents is widened on both sides by
  alpha (max - min), clipped to the bounds, and each of the two offspring draws
  every parameter uniformly in it; uncrossed pairs pass as copies;
* non-uniform (Michalewicz) mutation of every gene with probability
  p_m(g) = p_m0 (1 - g/G) + p_m1 g/G [A: p_m0 = 0.5, p_m1 = 0.1]; the mutated gene
  moves towards an (equally likely) bound by Delta(g, d) = d (1 - r^((1 - g/G)^b)),
  d the distance to that bound, r ~ U(0,1), b = 4 [A]: probability and step both
  decay over the generations g = 1..G (G = max_generations);
* elitism [A]: if no offspring beats the best candidate so far, it replaces the
  worst offspring (so the minimum Is per generation never rises);
* stop when the minimum Is improved by at most ``tolerance + rel_tolerance * Is``
  over the last ``window`` generations [A: 1e-9 m s absolute + 1e-3 relative, 20
  generations; spec's 1e-6 m s absolute stops runs at Is ~ 1e-5 m s far too early
  on a clean recording], or after ``max_generations`` [A: 100, Fig. 3.5's axis];
* copies (uncrossed, unmutated offspring and the elite) keep their known cost and
  are not simulated again (deterministic model: same vector, same Is).

:func:`identify` runs the independent GAs in lockstep and simulates the
populations of all active runs in ONE batched, numba-parallel call per generation
(50 runs x 10 candidates); each run has its own random stream
(``SeedSequence(seed).spawn(runs)``) and its result is identical to
``run_ga(problem, seed=that_child)`` alone. Statistics (3.12f,g): mean
``p_e = sum p_ei / R`` and ``SD% = 100 sqrt(sum (p_ei - p_e)^2 / R) / p_e``
(population SD, divisor R, as printed).

Held-out prediction and bias (issue 4; docs/identification.md)
---------------------------------------------------------------
:func:`predict` replays a recording's voltage open loop into a model (the
identification kernel above, from rest) and scores the predicted y against the
recorded y by Is (3.12d) and by the IAE (3.17a) of the prediction error,
``int |y_model - y| dt / (a n T)``, a the recording's demand amplitude (the
normalisation of ``ehas_bringup.analysis.indices``). :func:`reference_models` gives what the
identified model is compared with: the catalogue model (the rig file's Table 3.2/3.3
means), the identification model with the rig's true values, and the rig's own
plant model (its friction/leakage laws, without the rig effects the kernel lacks).
:func:`bias_report` gives per parameter the bias of the mean (3.12f) from the rig's
true value, in SDs (3.12g) and the bound the mean sits at (:func:`bound_hits`: within
1 % of the bound range).

Re-identification for condition monitoring (thesis sec. 4.6 step 2; docs/identification.md)
------------------------------------------------------------------------------------------
:func:`condition_parameters` is the condition decision set c_vA (c_vB tied 2:1), c_lA (c_lB
tied 2:1), c_lc, F_c, sigma_v over :class:`ConditionBounds` [A]; every other value stays at a
base model (a baseline identification or the catalogue). :func:`identify` (RCGA) or
:func:`identify_de_runs` (DE) on a baseline and on a later recording with the same seeds and
settings; :func:`condition_changes` gives the change of every mean, whether it exceeds the
runs' spread and the minimum change (:class:`ConditionThresholds` [A]), and the thesis'
reading (:data:`CONDITION_READINGS`); friction is read through F_m = F_c + sigma_v v_m
(:func:`friction_speed`). :func:`aged_decision_values` gives a rig's true values under its
ageing profile.

No rclpy. SI units throughout; Tables 3.2/3.3 print V_0 in 1e-4 m^3, Q_c in
1e-4 m^3/s, Q_l in 1e-6 m^3/s, v_s in mm/s and P_ci in MPa (``table_scale``).
"""
from .decision import CFF_PARAMETERS, DECISION_VECTORS, DecisionParameter, OSFF_PARAMETERS
from .problem import IdentificationProblem, make_problem, problem_from_run
from .operators import (blx_alpha, blx_interval, fitness_from_cost, mutation_probability, nonuniform_mutation,
                        roulette_select)
from .rcga import GAResult, GASettings, IdentificationResult, identify, run_ga
from .de import DEResult, identify_de, identify_de_runs
from .validation import (bias_report, bound_hits, decision_values, format_bias_table, format_predictions, predict,
                         Prediction, prediction_labels, reference_models, validate)
from .condition import (aged_decision_values, aged_model, CONDITION_BOUNDS, condition_changes, condition_findings,
                        condition_parameters, condition_problem, CONDITION_READINGS, CONDITION_THRESHOLDS,
                        ConditionBounds, ConditionThresholds, format_condition_table, friction_speed)
from .plots import plot_convergence, plot_prediction

from . import rcga

# private names used as ``identification._Run`` / ``identification._evaluate`` (tests)
_Run, _evaluate = rcga._Run, rcga._evaluate

__all__ = ['DecisionParameter', 'OSFF_PARAMETERS', 'CFF_PARAMETERS', 'DECISION_VECTORS', 'IdentificationProblem',
           'make_problem', 'problem_from_run', 'GASettings', 'GAResult', 'IdentificationResult', 'DEResult',
           'run_ga', 'identify', 'identify_de', 'identify_de_runs', 'plot_convergence', 'roulette_select',
           'blx_interval', 'blx_alpha', 'mutation_probability', 'nonuniform_mutation', 'fitness_from_cost',
           'decision_values', 'bound_hits', 'bias_report', 'format_bias_table', 'Prediction', 'predict',
           'prediction_labels', 'reference_models', 'validate', 'format_predictions', 'plot_prediction',
           'ConditionBounds', 'CONDITION_BOUNDS', 'CONDITION_READINGS', 'condition_parameters', 'condition_problem',
           'aged_model', 'aged_decision_values', 'ConditionThresholds', 'CONDITION_THRESHOLDS', 'friction_speed',
           'condition_changes', 'condition_findings', 'format_condition_table']

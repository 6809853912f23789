"""The grey-box output-error fit of :func:`identify`: the twin re-simulated against a run.

The run's commands (:class:`~viscobeam_ros.identify.data.FitData`) drive the model of each
candidate parameter set through its amplifier (``actuator.*``: DAC, delay) and its sensors
(``sensors.*`` without their noise: filter, encoder rate, bias), and the weighted
differences to the measured channels (each divided by its noise level) are minimised by
``scipy.optimize.least_squares`` in log coordinates (linear ones for keys that may be
negative), within bounds.  The Jacobian is one :func:`~viscobeam_ros.sim.batch.
simulate_batch` call per iteration: the perturbed parameter sets as one batch.  The hub's
initial angle and, on request, the sensor biases (linear offsets, analytic columns) and the
command delay (a batched search over ``actuator.delay_ticks``) are estimated with them.
Method, statistics and warnings: docs/identification.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import optimize, stats

from ..errors import ViscobeamError
from ..model.parameters import ArmParameters, parameter_specs
from ..model.statespace import linearize, modal_summary
from ..model.system import ArmSystem
from ..sim.batch import simulate_batch
from ..sim.signals import VoltageTable
from .data import CHANNEL_UNITS, CHANNELS, DataError, FitData, slowest_time
from .keys import FitKey, fit_keys

#: Forward-difference step of the Jacobian in fit coordinates (a relative change of 1e-6
#: of a log-coordinate key): far above the simulation's rounding (1e-13 relative), far
#: below the curvature of the fit (a parameter's 95 % interval is 1e-3 or wider).
DIFFERENCE_STEP = 1e-6
#: Confidence level of the intervals.
CONFIDENCE = 0.95
#: Largest |correlation| of two estimates before they are reported as not separable.
CORRELATION_LIMIT = 0.99
#: Smallest ratio of the smallest to the largest singular value of the weighted Jacobian
#: before it counts as singular (numpy's rank tolerance for float64 is ~1e-12 of it).
SINGULAR_RATIO = 1e-10
#: A quantity whose share of a singular direction exceeds this has an infinite error.
UNSEEN_COMPONENT = 1e-3
#: Noise level of a channel whose sensor model has none (an ideal sensor): this fraction
#: of the channel's standard deviation (it then weighs like a channel measured to 0.1 %).
NOISE_FLOOR_FRACTION = 1e-3
#: Most simulations of the nominal parameter set (least_squares' ``max_nfev``).
MAX_EVALUATIONS = 60
#: Tolerances of least_squares on the cost, the step and the gradient.
TOLERANCE = 1e-10
#: A run must last this many time constants of the model's slowest real mode ...
MIN_TIME_CONSTANTS = 3.0
#: ... and this many periods of its first flexible mode.
MIN_MODE_CYCLES = 5.0
#: Ticks between the set a lock-step command answers and the row of the bag it is
#: recorded in (:func:`acting_commands`).
LOCKSTEP_LAG = 1
#: The first prefix of a run fitted, s (at least the run's minimum; :func:`stages`).
FIRST_STAGE = 2.5
#: ``--estimate-delay`` searches ``actuator.delay_ticks`` from 0 to this.
MAX_DELAY_SEARCH = 5
#: The prediction's sensors: the noise off (it is the residual), the encoder unquantised
#: (its rounding is noise of a count / sqrt(12), in the angle's noise level).
PREDICTION_SENSORS = {"sensors.angle_noise": 0.0, "sensors.velocity_noise": 0.0,
                      "sensors.tip_noise": 0.0, "sensors.current_noise": 0.0,
                      "sensors.encoder_counts": 0}
#: The sensor biases ``estimate_bias`` adds (channel: what it is).
BIASES = {"tip": "strain-gauge zero", "current": "current-sensor offset"}
#: What excitation identifies the keys of each section (docs/identification.md, "Warnings").
HINTS = {
    "beam": "a chirp or multisine through the first flexible modes ({modes}) with the tip "
            "deflection recorded",
    "payload": "a chirp or multisine through the first flexible modes ({modes}) with the "
               "tip deflection recorded",
    "hub": "a larger low-frequency drive (a PRBS with bits of about the mechanical time "
           "constant{tau}, or a square wave) with the hub angle recorded",
    "motor": "a drive of several amplitudes, slower and faster than the mechanical time "
             "constant{tau}, with the armature current recorded",
    "friction": "slow motions with many reversals at several amplitudes",
    "joint": "a chirp up past the joint's mode with the hub angle recorded",
    "actuator": "a command of varying amplitude",
    "sensors": "a longer record of that channel",
}


class FitError(ViscobeamError, RuntimeError):
    """A fit that failed after its input was accepted (did not converge, the model
    diverged); one line."""


@dataclass(frozen=True)
class Estimate:
    """One estimated quantity.

    Attributes
    ----------
    name : str
        Model key, or ``offset.<channel>`` for a linear offset (the hub's initial angle
        ``offset.theta``, a sensor bias).
    unit : str
    initial, fitted : float
        Start and result.
    stderr : float
        Standard error (delta method through the coordinate).
    low, high : float
        The 95 % confidence interval (mapped from the coordinate: asymmetric for log keys),
        cut at the search bounds of a model key.
    """

    name: str
    unit: str
    initial: float
    fitted: float
    stderr: float
    low: float
    high: float

    @property
    def change(self) -> float:
        """``fitted / initial - 1`` (``nan`` from 0)."""
        return self.fitted / self.initial - 1.0 if self.initial else math.nan


@dataclass
class FitResult:
    """What :func:`identify` found.

    Attributes
    ----------
    params : ArmParameters
        The base config with the fitted values (and the estimated ``actuator.delay_ticks``).
    estimates : list of Estimate
        The fitted keys, then the offsets.
    correlation : ndarray
        Correlation matrix of the estimates, in their order.
    fit : dict of str to float
        ``(1 - NRMSE) * 100`` per channel on the estimation data.
    validation : dict of str to float or None
        The same on the validation run (``None`` without one).
    warnings : list of str
        What the data cannot identify, and which excitation would help.
    prediction, measured : dict of str to ndarray
        The fitted twin's channels and the measured ones (estimation run).
    validation_prediction, validation_measured : dict or None
    sigma : dict of str to float
        Noise level of each channel (its weight is ``1 / sigma``).
    evaluations, jacobians : int
        Simulations of the nominal set, batched Jacobians.
    scale : float
        Reduced chi-square ``sum(r^2) / (m - p)`` the covariance is scaled by (about 1 when
        the noise levels are right).
    delay_ticks : int
        ``actuator.delay_ticks`` of the result.
    message : str
        least_squares' reason for stopping.
    """

    params: ArmParameters
    estimates: list[Estimate]
    correlation: np.ndarray
    fit: dict[str, float]
    validation: dict[str, float] | None
    warnings: list[str]
    prediction: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    sigma: dict[str, float]
    evaluations: int
    jacobians: int
    scale: float
    delay_ticks: int
    message: str
    validation_prediction: dict[str, np.ndarray] | None = None
    validation_measured: dict[str, np.ndarray] | None = None
    dt: float = 0.0
    notes: list[str] = field(default_factory=list)


def fit_percent(measured: np.ndarray, predicted: np.ndarray) -> float:
    """``(1 - ||y - yhat|| / ||y - mean(y)||) * 100``: 100 for a perfect fit, 0 for the
    mean, negative for worse (``nan`` for a constant channel)."""
    spread = float(np.linalg.norm(measured - np.mean(measured)))
    if spread == 0.0:
        return math.nan
    return (1.0 - float(np.linalg.norm(measured - predicted)) / spread) * 100.0


def noise_levels(params: ArmParameters, data: FitData) -> dict[str, float]:
    """Noise level (std, SI) of each measured channel from ``sensors.*``: the encoder's
    count ``q`` adds ``q / sqrt(12)`` to the angle; an encoder rate is the difference of two
    angles over ``dt``; a channel without a noise model gets
    :data:`NOISE_FLOOR_FRACTION` of its spread."""
    s = params.sensors
    q = 2.0 * math.pi / s.encoder_counts if s.encoder_counts else 0.0
    angle = math.hypot(s.angle_noise, q / math.sqrt(12.0))
    rate = (math.hypot(s.velocity_noise, math.sqrt(2.0) * angle / data.dt)
            if s.velocity == "encoder" else s.velocity_noise)
    model = {"theta": angle, "omega": rate, "tip": s.tip_noise, "current": s.current_noise}
    out = {}
    for channel, values in data.channels.items():
        sigma = model[channel]
        if sigma <= 0.0:
            sigma = NOISE_FLOOR_FRACTION * float(np.std(values))
        if sigma > 0.0:
            out[channel] = sigma
    return out


def required_duration(params: ArmParameters) -> tuple[float, str]:
    """The shortest run (s) that resolves the slowest dynamics of ``params``, and what they
    are: :data:`MIN_TIME_CONSTANTS` of the slowest real mode, :data:`MIN_MODE_CYCLES` of
    the first flexible mode."""
    modes = modal_summary(linearize(ArmSystem(params, "motor")))
    needs = [(0.0, "none")]
    real = [m for m in modes if not m.oscillatory and m.frequency > 0]
    waves = [m for m in modes if m.oscillatory]
    if real:
        tau = 1.0 / min(m.frequency for m in real)
        needs.append((MIN_TIME_CONSTANTS * tau,
                      f"{MIN_TIME_CONSTANTS:g} time constants of {tau:.3g} s"))
    if waves:
        f1 = min(m.frequency_hz for m in waves)
        needs.append((MIN_MODE_CYCLES / f1, f"{MIN_MODE_CYCLES:g} periods of the first "
                                            f"flexible mode at {f1:.3g} Hz"))
    return max(needs)


def _mode_text(params: ArmParameters) -> tuple[str, str]:
    """The first two flexible modes (Hz) and the slowest time constant, for the hints."""
    try:
        modes = modal_summary(linearize(ArmSystem(params, "motor")))
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        return "the first modes", ""
    waves = [f"{m.frequency_hz:.3g} Hz" for m in modes if m.oscillatory][:2]
    real = [1.0 / m.frequency for m in modes if not m.oscillatory and m.frequency > 0]
    return (" and ".join(waves) or "the first modes",
            f" ({max(real):.3g} s)" if real else "")


def acting_commands(params: ArmParameters, data: FitData) -> np.ndarray:
    """The command latched on each tick of ``data`` (before the amplifier).

    In lock-step the command answering the set stamped ``t_j`` is latched when that set was
    published, ``d`` ticks after it was taken (``d`` the ``sensors.delay_ticks``;
    docs/simulator.md, "Lock-step"): a lock-step bag's commands (``data.period``) act ``d``
    ticks after their row.  A bag placed by receive time holds on row ``j`` the last
    command received before that row's set, which answered the set published one tick
    earlier: it acts ``d -`` :data:`LOCKSTEP_LAG` ticks after its row.  A simulate CSV's
    commands are the acting ones."""
    if data.applied:
        return data.command
    shift = params.sensors.delay_ticks - (0 if data.period else LOCKSTEP_LAG)
    if shift > 0:
        return np.concatenate([np.zeros(shift), data.command[:-shift]])
    if shift < 0:
        return np.concatenate([data.command[-shift:], np.full(-shift, data.command[-1])])
    return data.command


class _Problem:
    """The residuals of one run and their Jacobian (one batched simulation per call)."""

    def __init__(self, params: ArmParameters, data: FitData, keys: list[FitKey],
                 biases: Sequence[str], integrator: str) -> None:
        self.params, self.data, self.keys, self.integrator = params, data, keys, integrator
        self.sigma = noise_levels(params, data)
        self.channels = [c for c in CHANNELS if c in self.sigma]
        # offsets: the hub's initial angle (the state at rest, turned), then the biases
        self.offsets = (["theta"] if "theta" in self.channels else []) + \
            [c for c in biases if c in self.channels]
        self.measured = {c: data.channels[c] for c in self.channels}
        self.weights = np.concatenate([np.full(data.samples, 1.0 / self.sigma[c])
                                       for c in self.channels])
        self.target = np.concatenate([self.measured[c] for c in self.channels])
        self.signal = VoltageTable(data.t, acting_commands(params, data))
        self.evaluations = 0
        self.jacobians = 0
        self._cache: dict[bytes, np.ndarray] = {}

    @property
    def size(self) -> int:
        return len(self.keys) + len(self.offsets)

    def parameter_set(self, x: np.ndarray, base: ArmParameters | None = None) -> ArmParameters:
        values = {k.key: k.value(float(v)) for k, v in zip(self.keys, x)}
        return (base or self.params).with_values(values)

    def _prediction_set(self, params: ArmParameters) -> ArmParameters:
        values: dict[str, object] = dict(PREDICTION_SENSORS)
        if self.data.applied:        # the voltage of a simulate CSV is already the acting one
            values.update({"actuator.delay_ticks": 0, "actuator.voltage_resolution": 0.0})
        return params.with_values(values)

    def predict(self, sets: Sequence[ArmParameters]) -> list[np.ndarray | Exception]:
        """The channels of each parameter set, stacked as :attr:`target` (no offsets)."""
        results = simulate_batch([self._prediction_set(p) for p in sets], self.signal,
                                 self.data.duration, self.data.dt, self.integrator)
        out: list[np.ndarray | Exception] = []
        names = dict(zip(CHANNELS, ("measured_theta", "measured_omega", "measured_tip",
                                    "measured_current")))
        for result in results:
            if isinstance(result, Exception):
                out.append(result)
                continue
            stacked = np.concatenate([result.measured[names[c]] for c in self.channels])
            out.append(stacked if np.all(np.isfinite(stacked)) else
                       FloatingPointError("a non-finite output"))
        return out

    def offset_columns(self) -> np.ndarray:
        n = self.data.samples
        cols = np.zeros((n * len(self.channels), len(self.offsets)))
        for j, channel in enumerate(self.offsets):
            k = self.channels.index(channel)
            cols[k * n:(k + 1) * n, j] = 1.0
        return cols

    def _nominal(self, x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in self._cache:
            self.evaluations += 1
            (predicted,) = self.predict([self.parameter_set(x)])
            if isinstance(predicted, Exception):
                raise FitError(f"the twin cannot be simulated at "
                               f"{self._describe(x)} ({predicted})")
            self._cache = {key: predicted}
        return self._cache[key]

    def _describe(self, x: np.ndarray) -> str:
        return ", ".join(f"{k.key} = {k.value(float(v)):.6g}" for k, v in zip(self.keys, x))

    def residuals(self, z: np.ndarray) -> np.ndarray:
        x, b = z[:len(self.keys)], z[len(self.keys):]
        predicted = self._nominal(x) + self.offset_columns() @ b
        return (predicted - self.target) * self.weights

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        x = z[:len(self.keys)]
        base = self._nominal(x)
        self.jacobians += 1
        sets = []
        for i in range(len(self.keys)):
            step = x.copy()
            step[i] += DIFFERENCE_STEP
            sets.append(self.parameter_set(step))
        columns = []
        for i, predicted in enumerate(self.predict(sets) if sets else []):
            if isinstance(predicted, Exception):
                raise FitError(f"the twin cannot be simulated near {self._describe(x)} "
                               f"({self.keys[i].key} changed: {predicted})")
            columns.append((predicted - base) / DIFFERENCE_STEP)
        model = np.column_stack(columns) if columns else np.zeros((base.size, 0))
        return np.hstack([model, self.offset_columns()]) * self.weights[:, None]

    def initial_offsets(self, x: np.ndarray) -> np.ndarray:
        """Offsets at ``x``: the hub angle's mean difference (a start at rest), biases 0."""
        n = self.data.samples
        predicted = self._nominal(x)
        out = []
        for channel in self.offsets:
            k = self.channels.index(channel)
            out.append(float(self.measured[channel][0] - predicted[k * n])
                       if channel == "theta" else 0.0)
        return np.array(out)

    def split(self, predicted: np.ndarray) -> dict[str, np.ndarray]:
        n = self.data.samples
        return {c: predicted[k * n:(k + 1) * n] for k, c in enumerate(self.channels)}


def _check_keys_against_data(problem: _Problem) -> None:
    if not problem.channels:
        raise DataError(f"{problem.data.source}: every measured channel is constant and "
                        f"without a noise model; nothing to fit")


def _best_delay(problem: _Problem, x: np.ndarray, z: np.ndarray) -> int | None:
    """``actuator.delay_ticks`` from 0 to :data:`MAX_DELAY_SEARCH` with the smallest cost
    at ``z`` (one batch), or ``None`` if the current one is best."""
    fitted = problem.parameter_set(x)
    candidates = list(range(MAX_DELAY_SEARCH + 1))
    sets = [fitted.with_values({"actuator.delay_ticks": d}) for d in candidates]
    offsets = problem.offset_columns() @ z[len(problem.keys):]
    costs = []
    for predicted in problem.predict(sets):
        costs.append(math.inf if isinstance(predicted, Exception) else
                     float(np.sum(((predicted + offsets - problem.target)
                                   * problem.weights) ** 2)))
    best = candidates[int(np.argmin(costs))]
    return None if best == fitted.actuator.delay_ticks else best


def _solve(problem: _Problem, max_evaluations: int,
           z0: np.ndarray | None = None) -> tuple[np.ndarray, object]:
    if z0 is None:
        x0 = np.zeros(len(problem.keys))
        z0 = np.concatenate([x0, problem.initial_offsets(x0)])
    bounds = [k.bounds for k in problem.keys] + [(-math.inf, math.inf)] * len(problem.offsets)
    lower, upper = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    if not problem.keys:    # the offsets only: a linear problem, one step
        solution = optimize.least_squares(problem.residuals, z0, jac=problem.jacobian,
                                          method="lm")
    else:
        solution = optimize.least_squares(
            problem.residuals, z0, jac=problem.jacobian, bounds=(lower, upper),
            method="trf", x_scale=1.0, max_nfev=max_evaluations, ftol=TOLERANCE,
            xtol=TOLERANCE, gtol=TOLERANCE)
    if solution.status == 0:
        raise FitError(f"the fit did not converge in {max_evaluations} evaluations (cost "
                       f"{solution.cost:.6g}); start nearer (--set), fit fewer keys, or "
                       f"excite more")
    if not solution.success:
        raise FitError(f"the fit failed: {solution.message}")
    return solution.x, solution


def stages(samples: int, first: int) -> list[int]:
    """The lengths (samples) of the growing prefixes fitted one after another: ``first``,
    doubled until the whole run (the last)."""
    lengths = []
    n = min(first, samples)
    while n < samples:
        lengths.append(n)
        n *= 2
    return lengths + [samples]


def _solve_growing(params: ArmParameters, data: FitData, keys: list[FitKey],
                   biases: Sequence[str], integrator: str, max_evaluations: int,
                   first: int) -> tuple[_Problem, np.ndarray, object]:
    """Fit the prefixes of :func:`stages`, each from the last one's result, and return the
    whole run's problem and solution.  A free hub integrates its errors: over a long run a
    start 15 % off leaves the twin's angle radians from the data, where the cost has other
    valleys; a prefix of a few seconds does not, and each longer one starts near its own
    minimum."""
    z = None
    evaluations = jacobians = 0
    for length in stages(data.samples, first):
        problem = _Problem(params, data.head(length), keys, biases, integrator)
        _check_keys_against_data(problem)
        z, solution = _solve(problem, max_evaluations, z)
        evaluations += problem.evaluations
        jacobians += problem.jacobians
    problem.evaluations, problem.jacobians = evaluations, jacobians
    return problem, z, solution


#: What :func:`_statistics` returns: estimates, correlation, chi-square scale, notes.
Statistics = tuple[list[Estimate], np.ndarray, float, list[str]]


def _statistics(problem: _Problem, z: np.ndarray) -> Statistics:
    jac = problem.jacobian(z)
    residual = problem.residuals(z)
    m, p = jac.shape
    dof = max(m - p, 1)
    scale = float(residual @ residual) / dof
    u, singular, vt = np.linalg.svd(jac, full_matrices=False)
    notes = []
    names = [k.key for k in problem.keys] + [f"offset.{c}" for c in problem.offsets]
    degenerate = singular <= SINGULAR_RATIO * singular[0] if singular.size else []
    if np.any(degenerate):
        worst = vt[int(np.argmin(singular))]
        leading = names[int(np.argmax(np.abs(worst)))]
        notes.append(f"singular Jacobian: the measured channels do not tell "
                     f"{leading} apart from the others (smallest singular value "
                     f"{singular[-1] / singular[0]:.2g} of the largest)")
    inverse = np.where(degenerate, 0.0, 1.0 / np.where(singular > 0, singular, 1.0) ** 2)
    covariance = (vt.T * inverse) @ vt * scale
    se = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    # a quantity with a part in a direction the data do not see has no finite error
    unseen = np.any(np.abs(vt[np.asarray(degenerate, dtype=bool)]) > UNSEEN_COMPONENT, axis=0)
    se = np.where(unseen, math.inf, se)
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(se, se)
    quantile = float(stats.t.ppf(0.5 + CONFIDENCE / 2.0, dof))
    estimates = []
    for i, key in enumerate(problem.keys):
        x = float(z[i])
        fitted = key.value(x)
        # the interval within the search bounds (reaching one is a warning)
        bottom, top = key.bounds
        half = quantile * se[i]
        low = key.value(max(x - half, bottom)) if math.isfinite(half) else key.low
        high = key.value(min(x + half, top)) if math.isfinite(half) else key.high
        stderr = fitted * se[i] if key.log else key.scale * se[i]
        estimates.append(Estimate(key.key, parameter_specs()[key.key].unit, key.start,
                                  fitted, float(stderr), low, high))
    start = problem.initial_offsets(np.zeros(len(problem.keys)))
    for j, channel in enumerate(problem.offsets):
        i = len(problem.keys) + j
        value = float(z[i])
        estimates.append(Estimate(f"offset.{channel}", CHANNEL_UNITS[channel],
                                  float(start[j]), value, float(se[i]),
                                  float(value - quantile * se[i]),
                                  float(value + quantile * se[i])))
    return estimates, correlation, scale, notes


def _warnings(problem: _Problem, estimates: list[Estimate], correlation: np.ndarray,
              singular_notes: list[str], params: ArmParameters) -> list[str]:
    modes, tau = _mode_text(params)

    def hint(name: str) -> str:
        section = name.split(".")[0]
        text = HINTS.get(section, "a longer record of that channel")
        return text.format(modes=modes, tau=tau)

    out = []
    for note in singular_notes:
        leading = next((e.name for e in estimates if e.name in note), "")
        out.append(f"{note}; excitation that would help: {hint(leading)}")
    for key, estimate in zip(problem.keys, estimates):
        if estimate.low <= key.low * (1 + 1e-9) or estimate.high >= key.high * (1 - 1e-9):
            out.append(f"{key.key}: the {CONFIDENCE:.0%} interval [{estimate.low:.4g}, "
                       f"{estimate.high:.4g}] reaches a bound of the search "
                       f"[{key.low:.4g}, {key.high:.4g}]: the data hardly constrain it; "
                       f"excitation that would help: {hint(key.key)}")
    names = [e.name for e in estimates]
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(correlation[i, j]) > CORRELATION_LIMIT:
                out.append(f"{names[i]} and {names[j]} are correlated "
                           f"({correlation[i, j]:+.4f}): the data fix a combination of "
                           f"them, not each; excitation that would help: {hint(names[i])}")
    return out


def identify(params: ArmParameters, data: FitData, keys: Sequence[str],
             validation: FitData | None = None, estimate_bias: bool = False,
             estimate_delay: bool = False, integrator: str = "auto",
             max_evaluations: int = MAX_EVALUATIONS) -> FitResult:
    """Fit ``keys`` of ``params`` to the run ``data``; validate on ``validation``.

    Parameters
    ----------
    params : ArmParameters
        The base config (start values, the sensors and amplifier of the rig).
    data : FitData
        Estimation run.
    keys : sequence of str
        Real-valued model keys to fit (:func:`fit_keys`).
    validation : FitData, optional
        A second run: the fitted twin's fit on it (its initial hub angle re-estimated).
    estimate_bias : bool
        Estimate the strain-gauge zero and the current-sensor offset too.
    estimate_delay : bool
        Estimate ``actuator.delay_ticks`` (0 .. :data:`MAX_DELAY_SEARCH`; refitted if it
        changes).
    integrator : str
        Of the re-simulations (:func:`~viscobeam_ros.sim.simulator.simulate`).
    max_evaluations : int
        Most simulations of the nominal set.

    Raises
    ------
    ParameterError
        For a key that cannot be fitted (:func:`fit_keys`).
    DataError
        For a run too short for the slowest dynamics of ``params``, or without a usable
        channel; for a validation run of another tick.
    FitError
        If the fit does not converge or the model cannot be simulated.
    """
    fitted_keys = fit_keys(params, keys)
    if data.applied and estimate_delay:
        raise DataError(f"{data.source}: its voltage is the one applied (a simulate CSV); "
                        f"the command delay can be estimated from a recording of the "
                        f"commands as sent (a bag)")
    needed, what = required_duration(params)
    slowest_time(data.duration, needed, what, data.source)
    if validation is not None and abs(validation.dt - data.dt) > 1e-9 * data.dt:
        raise DataError(f"{validation.source}: tick {validation.dt:g} s, the estimation "
                        f"run's is {data.dt:g} s; validate on a run of the same rate")
    biases = tuple(BIASES) if estimate_bias else ()
    first = int(math.ceil(max(needed, FIRST_STAGE) / data.dt)) + 1
    problem, z, solution = _solve_growing(params, data, fitted_keys, biases, integrator,
                                          max_evaluations, first)
    notes = []
    if estimate_delay:
        best = _best_delay(problem, z[:len(fitted_keys)], z)
        if best is not None:
            notes.append(f"actuator.delay_ticks: {params.actuator.delay_ticks} -> {best} "
                         f"(the smallest cost of 0..{MAX_DELAY_SEARCH}); refitted")
            evaluations, jacobians = problem.evaluations, problem.jacobians
            problem = _Problem(params.with_values({"actuator.delay_ticks": best}), data,
                               fitted_keys, biases, integrator)
            z, solution = _solve(problem, max_evaluations, z)
            problem.evaluations += evaluations
            problem.jacobians += jacobians
    estimates, correlation, scale, singular = _statistics(problem, z)
    fitted = problem.parameter_set(z[:len(fitted_keys)])
    if estimate_bias and "tip" in problem.offsets:
        tip = next(e for e in estimates if e.name == "offset.tip")
        fitted = fitted.with_values({"sensors.tip_bias": params.sensors.tip_bias
                                     + tip.fitted})
    predicted = problem.split(problem.residuals(z) / problem.weights + problem.target)
    fit = {c: fit_percent(problem.measured[c], predicted[c]) for c in problem.channels}
    result = FitResult(fitted, estimates, correlation, fit, None,
                       _warnings(problem, estimates, correlation, singular, fitted),
                       predicted, problem.measured, problem.sigma, problem.evaluations,
                       problem.jacobians, scale, fitted.actuator.delay_ticks,
                       str(solution.message), dt=data.dt, notes=notes)
    if validation is not None:
        result.validation_prediction, result.validation_measured, result.validation = \
            validate(problem, z, validation)
    return result


def validate(problem: _Problem, z: np.ndarray,
             data: FitData) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray],
                                     dict[str, float]]:
    """The fitted twin of ``problem`` at ``z`` on another run: its channels, the measured
    ones and the fit per channel; the hub's initial angle is that run's own (least squares:
    the mean difference), the sensor biases are the fitted ones."""
    fitted = problem.parameter_set(z[:len(problem.keys)])
    other = _Problem(fitted, data, [], (), problem.integrator)
    (predicted,) = other.predict([fitted])
    if isinstance(predicted, Exception):
        raise FitError(f"the fitted twin cannot be simulated on {data.source} ({predicted})")
    channels = other.split(predicted)
    biases = dict(zip(problem.offsets, z[len(problem.keys):]))
    measured = {c: data.channels[c] for c in other.channels}
    for channel in channels:
        if channel == "theta":
            channels[channel] = channels[channel] + float(np.mean(measured[channel]
                                                                  - channels[channel]))
        elif channel in biases:
            channels[channel] = channels[channel] + float(biases[channel])
    fit = {c: fit_percent(measured[c], channels[c]) for c in channels}
    return channels, measured, fit

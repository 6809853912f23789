"""The task of ``viscobeam/FlexibleArm-v0`` without Gymnasium: its settings, the model from a
config, the per-episode draws (domain randomisation in the sweep's SPEC grammar, reference,
initial state, sensor seed) and the arms' compiled state for one or many environments.

:class:`ArmBatch` holds B arms as stacked step programs (sim/compiled.py) and steps them in
one call of the batched kernel (``kernels.run_batch``), or one arm in one call of
``kernels.advance``.  Definitions, units and defaults: docs/gym.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping, Sequence

import numpy as np

from ..io.config import find_config, load_config
from ..model.parameters import ArmParameters, ParameterError
from ..model.system import ArmSystem
from ..sim import block, kernels
from ..sim.actuators import SUPPLY_VOLTAGE_LIMIT, ActuatorModel
from ..sim.sensors import NOISE_CHANNELS, SensorModel
from ..sim.simulator import Simulator, _recorded_width
from ..sweep.spec import Distribution, GridAxis, SpecError, parse_spec
from . import kernels as sense_kernels

#: The default task's model: the soft arm (first flexible mode 3 Hz; the PD and LQG
#: designs' defaults are tuned for it, docs/control.md).
DEFAULT_CONFIG = "soft_arm.yaml"
#: Largest control period, s, and most substeps per period.
MAX_CONTROL_PERIOD = 1.0
MAX_SUBSTEPS = 1000
#: Hub-rate range of the observation, rad/s (the soft arm's no-load speed at 24 V is
#: 24 V / (N K_m) = 40 rad/s).
RATE_RANGE = 100.0
#: The observed angle saturates at this multiple of the angle limit (the episode ends at
#: the limit; the sample of that tick is still in range).
ANGLE_RANGE_FACTOR = 2.0
#: The observed current saturates at this multiple of the stall current V_lim / R.
CURRENT_RANGE_FACTOR = 2.0
#: Normal draws of the sensor noise taken from the generator at once (the same stream as
#: one tick at a time: ``Generator.standard_normal`` fills in order).
NOISE_BLOCK = 1024
#: Keys never randomised (the actuator, the sensors' delay: one model of them per batch).
FIXED_SECTIONS = ("actuator.", "sensors.delay_ticks")
#: Keys whose randomisation can switch the sensor noise on.
NOISE_KEYS = ("sensors.",)
#: Largest seed drawn for an episode's sensor noise (PCG64 takes any non-negative int).
SEED_BOUND = 2**63


@dataclass(frozen=True)
class Task:
    """Settings of the task (the keyword arguments of the environments).

    Attributes
    ----------
    control_period : float
        Period an action is held, s.
    substeps : int
        Simulator steps per control period (substep ``control_period / substeps``).
    voltage_limit : float
        Supply limit, V: the action ``a`` in [-1, 1] is the voltage ``a * voltage_limit``.
    angle_limit : float
        The episode terminates when ``|theta|`` exceeds it, rad.
    horizon : int
        Control periods of an episode before truncation.
    reference_range : float
        The reference is drawn uniformly from ``[-reference_range, reference_range]`` rad
        per episode (unless ``options["reference"]`` sets it).
    tracking_weight : float
        Weight of ``(theta - theta_ref)^2`` in the cost, 1/rad^2.
    vibration_weight : float
        Weight of ``w_tip^2`` (true tip deflection), 1/m^2.
    effort_weight : float
        Weight of ``V^2`` (acting voltage), 1/V^2.
    termination_penalty : float
        Subtracted from the reward of the step that reaches the angle limit.
    """

    control_period: float = 0.01
    substeps: int = 10
    voltage_limit: float = SUPPLY_VOLTAGE_LIMIT
    angle_limit: float = 2.0
    horizon: int = 300
    reference_range: float = 1.0
    # the LQG design's Bryson ratios (control/design.py: 0.1 rad ~ 1 cm ~ 5 V), per rad^2
    tracking_weight: float = 1.0
    vibration_weight: float = 100.0
    effort_weight: float = 4.0e-4
    termination_penalty: float = 100.0

    def __post_init__(self) -> None:
        positive = {"control_period": MAX_CONTROL_PERIOD, "voltage_limit": 1e4,
                    "angle_limit": 1e3}
        for name, bound in positive.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 < value <= bound):
                raise ValueError(f"{name} must be a number > 0 and <= {bound:g}, got {value!r}")
        for name in ("substeps", "horizon"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or \
                    not 1 <= value <= (MAX_SUBSTEPS if name == "substeps" else 10**9):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("reference_range", "tracking_weight", "vibration_weight",
                     "effort_weight", "termination_penalty"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.reference_range > self.angle_limit:
            raise ValueError(f"reference_range ({self.reference_range:g} rad) must not exceed "
                             f"angle_limit ({self.angle_limit:g} rad)")

    def reward_settings(self) -> np.ndarray:
        """The weights, penalty and angle limit as the sensor stage reads them
        (gym/kernels.py ``W_*``)."""
        return np.array([self.tracking_weight, self.vibration_weight, self.effort_weight,
                         self.termination_penalty, self.angle_limit])

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The settings' names (keyword arguments)."""
        return tuple(f.name for f in fields(cls))

    def reward(self, error: Any, tip: Any, voltage: Any, terminated: Any) -> Any:
        """``-(w_t e^2 + w_v w_tip^2 + w_e V^2) - penalty * terminated`` (floats or arrays):
        the documented formula, the reference of the compiled one (gym/kernels.py)."""
        return -(self.tracking_weight * error * error + self.vibration_weight * tip * tip
                 + self.effort_weight * voltage * voltage) \
            - self.termination_penalty * terminated


def model_parameters(config_file: str | None = DEFAULT_CONFIG,
                     overrides: Sequence[str] | Mapping[str, Any] = ()) -> ArmParameters:
    """The arm of ``config_file`` (a path or a shipped config's name; ``None``: the package
    defaults) with ``--set``-style overrides (``"beam.viscosity=0"`` strings or a mapping).

    Raises
    ------
    ParameterError, ConfigError
        Naming the unknown key, bad value or unreadable file (io/config.py).
    """
    path = None if config_file is None else find_config(config_file)
    if isinstance(overrides, Mapping):
        return load_config(path).with_values(dict(overrides))
    if isinstance(overrides, str):
        overrides = [overrides]
    return load_config(path, list(overrides))


class Randomization:
    """Per-episode draws of model parameters from SPECs of the sweep grammar
    (sweep/spec.py): a distribution is sampled (its inverse CDF at a uniform draw), a list
    or range gives one of its values with equal probability.

    Parameters
    ----------
    specs : mapping of str to str
        Parameter key -> SPEC, e.g. ``{"beam.youngs_modulus": "uniform(5.6e10,8.4e10)"}``.
    params : ArmParameters
        The nominal arm (each key and the SPEC's values are checked on it now).

    Raises
    ------
    ValueError
        Naming the key for an unknown key or a value the key refuses, or the SPEC for a bad
        SPEC.
    """

    def __init__(self, specs: Mapping[str, str] | None, params: ArmParameters) -> None:
        self.specs: dict[str, GridAxis | Distribution] = {}
        for key, text in (specs or {}).items():
            if key.startswith(FIXED_SECTIONS):
                raise ValueError(f"randomize[{key!r}]: the {key.split('.')[0]} section is "
                                 f"not randomised (one actuator and one delay line serve "
                                 f"every arm of a batch)")
            try:
                spec = parse_spec(text)
            except SpecError as exc:
                raise ValueError(f"randomize[{key!r}]: {exc}") from None
            probes = spec.values if isinstance(spec, GridAxis) else \
                spec.ppf(np.array([0.5]))
            for value in probes:
                try:
                    params.with_values({key: value if isinstance(value, bool) else
                                        float(value)})
                except ParameterError as exc:
                    raise ValueError(f"randomize[{key!r}]: {exc}") from None
            self.specs[key] = spec

    def __bool__(self) -> bool:
        return bool(self.specs)

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's values (one uniform draw per key, in the order given)."""
        values: dict[str, Any] = {}
        for key, spec in self.specs.items():
            u = rng.random()
            if isinstance(spec, GridAxis):
                values[key] = spec.values[min(int(u * len(spec.values)), len(spec.values) - 1)]
            else:
                values[key] = float(spec.ppf(np.array([u]))[0])
        return values


@dataclass(frozen=True)
class Episode:
    """What one episode starts from: its model values, reference (rad), initial state
    (``None``: rest at ``theta0`` rad) and the seed of its sensor noise."""

    values: dict[str, Any]
    reference: float
    theta0: float
    state: np.ndarray | None
    sensor_seed: int


def draw_episode(rng: np.random.Generator, task: Task, randomization: Randomization,
                 options: Mapping[str, Any] | None) -> Episode:
    """An episode's draws from ``rng`` (always in this order: randomised values, reference,
    sensor seed, so one setting never shifts another's stream) and ``options``:
    ``"reference"`` (rad), ``"initial_theta"`` (rad, at rest) or ``"initial_state"`` (the
    full state vector, docs/gym.md).

    Raises
    ------
    ValueError
        For an unknown option or a value out of range (named).
    """
    options = dict(options or {})
    unknown = set(options) - {"reference", "initial_theta", "initial_state"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: reference, "
                         f"initial_theta, initial_state")
    values = randomization.draw(rng)
    reference = float(rng.uniform(-task.reference_range, task.reference_range))
    seed = int(rng.integers(SEED_BOUND))
    if "reference" in options:
        reference = _angle_option("reference", options["reference"], task.angle_limit)
    theta0 = _angle_option("initial_theta", options.get("initial_theta", 0.0), task.angle_limit)
    state = None
    if options.get("initial_state") is not None:
        state = np.array(options["initial_state"], dtype=float)
        if state.ndim != 1 or not np.all(np.isfinite(state)):
            raise ValueError(f"initial_state must be a finite state vector, got "
                             f"{options['initial_state']!r}")
    return Episode(values, reference, theta0, state, seed)


def _angle_option(name: str, value: Any, limit: float) -> float:
    try:
        angle = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a hub angle in rad, got {value!r}") from None
    if not (math.isfinite(angle) and abs(angle) < limit):
        raise ValueError(f"{name} must be a finite hub angle within the angle limit "
                         f"+-{limit:g} rad, got {value!r}")
    return angle


class Arm:
    """One arm of an episode: its simulator (step program, layout) and sensor/actuator
    models, built from the nominal parameters and the episode's values."""

    def __init__(self, params: ArmParameters, task: Task) -> None:
        if params.actuator.mode != "voltage":
            raise ValueError("actuator.mode must be 'voltage' for the environment (its action "
                             "is the armature voltage), got "
                             f"{params.actuator.mode!r}")
        self.params = params
        self.system = ArmSystem(params, "motor")
        self.sim = Simulator(self.system, task.control_period, "auto", task.substeps)
        if self.sim.stepper.program is None:
            raise ValueError("the model needs the compiled engine (an integrator other than "
                             "central-difference)")
        self.actuator = ActuatorModel(params, task.control_period, task.voltage_limit)
        self.sensors = SensorModel(params.sensors, task.control_period)
        lay = self.system.layout
        self.where = np.array([lay.theta, lay.omega, lay.tip,
                               0 if lay.has_current else -1], dtype=np.int64)

    def constants(self) -> np.ndarray:
        """The sensor constants of :func:`~viscobeam_ros.gym.kernels.sense`."""
        p, s = self.params.sensors, self.sensors
        return np.array([p.angle_noise, p.velocity_noise, p.tip_noise, p.current_noise,
                         s.quantum, 1.0 if p.velocity == "encoder" else 0.0, s.dt,
                         s.filter_pole, p.tip_bias])

    def initial_state(self, episode: Episode) -> np.ndarray:
        if episode.state is None:
            return self.system.rest_state(episode.theta0)
        if episode.state.shape != (self.system.layout.size,):
            raise ValueError(f"initial_state must have {self.system.layout.size} entries "
                             f"(docs/gym.md), got {episode.state.size}")
        return episode.state.copy()


class ArmBatch:
    """B arms of one state layout and kernel variant, stacked for one compiled call a step.

    Parameters
    ----------
    params : ArmParameters
        Nominal model.
    task : Task
    randomization : Randomization
    count : int
        Number of arms.
    """

    def __init__(self, params: ArmParameters, task: Task, randomization: Randomization,
                 count: int) -> None:
        self.params, self.task, self.randomization = params, task, randomization
        self.nominal = Arm(params, task)
        first = self.nominal.sim.stepper.program
        self.flags = first.flags
        self.nx = self.nominal.system.layout.size
        self.where = self.nominal.where
        self.arms = [self.nominal] * count
        self.ints = np.tile(first.ints, (count, 1))
        self.floats = np.tile(first.floats, (count, 1))
        self.mem = np.zeros((count, first.mem.size))
        self.counts = np.zeros((count, 3), dtype=np.int64)
        self.buf = np.zeros((count, first.buf.size))
        self.x = np.zeros((count, self.nx))
        self.u = np.zeros((count, 1, first.ints[kernels.I_NU]))
        self.data = np.empty((count, 1, _recorded_width(self.nominal.system)))
        self.states = np.empty((count, 0, self.nx))
        self.status = np.zeros(count, dtype=np.int64)
        self.taken = np.zeros(count, dtype=np.int64)
        self.consts = np.tile(self.nominal.constants(), (count, 1))
        self.memory = np.full((count, sense_kernels.N_MEMORY), np.nan)
        depth = self.nominal.sensors.delay + 1
        self.ring = np.zeros((count, depth, sense_kernels.N_CHANNELS))
        self.ticks = np.zeros(count, dtype=np.int64)
        self.noise = np.zeros((count, NOISE_CHANNELS))
        self.raw = np.zeros((count, sense_kernels.N_CHANNELS))
        self.obs = np.zeros((count, sense_kernels.N_CHANNELS + 1))
        self.reference = np.zeros(count)
        self.voltage = np.zeros(count)
        self.settings = task.reward_settings()
        self.reward = np.zeros(count)
        self.terminated = np.zeros(count, dtype=bool)
        #: Commands latched but not yet acting (the actuator's delay line), per arm, V.
        self.pending = np.zeros((count, self.nominal.actuator.delay))
        self.noisy = self.nominal.sensors.noisy or any(
            key.startswith(NOISE_KEYS) for key in randomization.specs)
        #: Whether every arm runs the nominal step program (``block.run_block``).
        self.shared = not randomization and block.block_eligible(self.flags) and \
            count >= BLOCK_MIN_ARMS
        self.block_buf = np.empty_like(first.buf)
        self.rngs: list[np.random.Generator | None] = [None] * count
        self.noise_blocks = [np.zeros((0, NOISE_CHANNELS))] * count
        self.noise_next = np.zeros(count, dtype=np.int64)
        self.low, self.high = observation_bounds(self.nominal, task)
        self._cache: dict[tuple, Arm] = {}

    def start(self, b: int, episode: Episode) -> None:
        """Arm ``b`` at the start of ``episode``: its model (rebuilt if randomised), state,
        step memory, sensor and actuator memory; its first observation into ``obs[b]``."""
        arm = self._arm(episode.values)
        program = arm.sim.stepper.program
        if program.flags != self.flags or program.floats.size != self.floats.shape[1] or \
                arm.sensors.delay + 1 != self.ring.shape[1]:
            raise ValueError(f"randomised values {episode.values} change the model's structure "
                             f"(kernel variant, size or sensor delay); randomise only values "
                             f"that keep it")
        self.arms[b] = arm
        self.ints[b], self.floats[b] = program.ints, program.floats
        self.mem[b], self.counts[b] = 0.0, 0
        self.x[b] = arm.initial_state(episode)
        self.consts[b] = arm.constants()
        self.memory[b] = np.nan
        self.ticks[b] = 0
        self.reference[b] = episode.reference
        self.voltage[b] = 0.0
        self.pending[b] = 0.0
        sensors = arm.sensors
        self.rngs[b] = np.random.Generator(np.random.PCG64(episode.sensor_seed)) \
            if sensors.noisy else None
        self.noise[b] = 0.0
        self.noise_blocks[b] = np.zeros((0, NOISE_CHANNELS))
        self.noise_next[b] = 0
        self._draw_noise(b)
        one = slice(b, b + 1)
        sense_kernels.sense(self.consts[one], self.memory[one], self.ring[one],
                            self.ticks[one], self.x[one], self.where, self.noise[one],
                            self.low, self.high, self.reference[one], self.raw[one],
                            self.obs[one], self.voltage[one], self.settings,
                            self.reward[one], self.terminated[one])

    def _arm(self, values: dict[str, Any]) -> Arm:
        if not values:
            return self.nominal
        key = tuple(sorted(values.items()))
        arm = self._cache.get(key)
        if arm is None:
            try:
                arm = Arm(self.params.with_values(values), self.task)
            except ParameterError as exc:
                raise ValueError(f"randomised values {values}: {exc}") from None
            if len(self._cache) < MAX_CACHED_ARMS:
                self._cache[key] = arm
        return arm

    def _draw_noise(self, b: int) -> None:
        rng = self.rngs[b]
        if rng is None:
            return
        k = self.noise_next[b]
        if k >= self.noise_blocks[b].shape[0]:
            self.noise_blocks[b] = rng.standard_normal((NOISE_BLOCK, NOISE_CHANNELS))
            k = 0
        self.noise[b] = self.noise_blocks[b][k]
        self.noise_next[b] = k + 1

    def act(self, voltage: np.ndarray) -> None:
        """Latch the commanded voltages (V, within the limit): the acting ones (the DAC and
        delay of sim/actuators.py; ``actuator.*`` is never randomised, so one model serves
        every arm) into ``u`` and ``voltage``."""
        actuator = self.nominal.actuator
        value = actuator.quantise(voltage) if self.params.actuator.voltage_resolution \
            else voltage
        line = self.pending
        if line.shape[1]:
            self.voltage[:] = line[:, 0]
            line[:, :-1] = line[:, 1:]
            line[:, -1] = value
        else:
            self.voltage[:] = value
        self.u[:, 0, 0] = self.voltage

    def step_all(self) -> None:
        """One control period of every arm in one compiled call -- ``block.run_block``
        (SIMD across the arms) while they share one step program, else
        ``kernels.run_batch`` -- then their sensors in one call."""
        if self.shared:
            program = self.nominal.sim.stepper.program
            block.run_block(program.ints, program.floats, self.mem, self.counts, self.x,
                            self.u, 1, self.data, self.states, self.status, self.taken,
                            self.block_buf, *self.flags[3:])
        else:
            kernels.run_batch(self.ints, self.floats, self.mem, self.counts, self.x, self.u,
                              1, self.data, self.states, self.buf, self.status, self.taken,
                              *self.flags)
        if self.status.any():                      # kernels.OK is 0
            failed = np.flatnonzero(self.status != kernels.OK).tolist()
            raise FloatingPointError(f"the arm's state became non-finite in environment(s) "
                                     f"{failed} (the step is refused; reset them)")
        if self.noisy:
            for b in range(len(self.arms)):
                self._draw_noise(b)
        self.sense()

    def sense(self) -> None:
        """Every arm's observation, reward and termination of its current state (one
        compiled call)."""
        sense_kernels.sense(self.consts, self.memory, self.ring, self.ticks, self.x, self.where,
                            self.noise, self.low, self.high, self.reference, self.raw, self.obs,
                            self.voltage, self.settings, self.reward, self.terminated)


#: Fewest arms stepped as a block (``block.run_block``): below, ``kernels.run_batch`` is
#: quicker (measured at n = 8, 10 substeps: 1 arm 13 us vs 39 us, about equal at 4, the
#: block 1.7x quicker at 16 and 3.5x at 64).
BLOCK_MIN_ARMS = 8
#: Most randomised arms kept for reuse (a list or range SPEC repeats its values).
MAX_CACHED_ARMS = 256


def observation_bounds(arm: Arm, task: Task) -> tuple[np.ndarray, np.ndarray]:
    """The observation's range: measured angle (rad), rate (rad/s), tip (m), current (A)
    and the reference (rad), see docs/gym.md."""
    params = arm.params
    current = CURRENT_RANGE_FACTOR * task.voltage_limit / params.motor.resistance
    high = np.array([ANGLE_RANGE_FACTOR * task.angle_limit, RATE_RANGE, params.beam.length,
                     current, task.angle_limit])
    return -high, high


def with_task(task: Task, values: Mapping[str, Any]) -> Task:
    """``task`` with the named settings changed (unknown names refused, named)."""
    unknown = set(values) - set(Task.names())
    if unknown:
        raise ValueError(f"unknown environment setting(s) {sorted(unknown)}; known: "
                         + ", ".join(Task.names()))
    return replace(task, **values)

"""Physical parameters of the flexible arm: frozen, validated, one source of truth.

Each parameter's default, unit, description and range live in one field's metadata here and
nowhere else; YAML configs, ``--set`` overrides and the ROS parameter declarations use its
dotted key (``beam.length``) and are generated from or checked against
:func:`parameter_specs`.  Reading and writing YAML is :mod:`viscobeam_ros.io.config`.
Defaults and their reading of the paper: docs/model.md and docs/paper-notes.md (items 1
and 2).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterable, Mapping, TypeAlias, TypeVar

import numpy as np

from ..errors import ParameterError as ParameterError  # noqa: F401 - re-exported


#: Allowed values of ``model.stencil``.
STENCILS = ("central", "paper")
#: Fewest segments for which the five-point fourth-difference stencil is defined (paper, Sec. 4).
MIN_SEGMENTS = 4
#: Most segments accepted; the cost of one step grows linearly, the stiffest mode as n^2.
MAX_SEGMENTS = 4096
#: Allowed values of ``sensors.velocity``: the true hub rate, or the backward difference of
#: the (quantised) angle over one tick, as a drive computes it from an encoder.
VELOCITY_SENSORS = ("ideal", "encoder")
#: Allowed values of ``actuator.mode``: a voltage amplifier, or a current-mode drive.
ACTUATOR_MODES = ("voltage", "current")
#: Longest sensor or actuator delay, ticks (1 s at the default 1 kHz).
MAX_DELAY_TICKS = 1000
#: Largest noise seed (numpy's PCG64 takes any non-negative integer; ROS integers are int64,
#: and 32 bits are plenty of distinct streams).
MAX_SEED = 2 ** 32 - 1


#: The value of a parameter: its spec's ``kind``.
ParameterValue: TypeAlias = bool | int | float | str
_Value = TypeVar("_Value", bool, int, float, str)


@dataclass(frozen=True)
class ParameterSpec:
    """Description of one dotted parameter key.

    Attributes
    ----------
    key : str
        Dotted name, ``"<section>.<field>"``.
    default : float, int, bool or str
        Default value (SI units).
    kind : type
        ``float``, ``int``, ``bool`` or ``str``.
    unit : str
        SI unit, ``""`` for dimensionless.
    description : str
        One line for humans (YAML comments, ROS parameter descriptors, ``--help``).
    low, high : float or None
        Range bounds; ``None`` means unbounded.
    low_open : bool
        ``True`` if the lower bound itself is excluded (``value > low``).
    choices : tuple of str or None
        Allowed values of a string parameter.
    off : float or None
        A value outside ``[low, high]`` that is allowed too because it switches the feature
        off (``0`` for "no limit", "disabled", "as fast as possible").
    """

    key: str
    default: ParameterValue
    kind: type[ParameterValue]
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] | None = None
    off: float | None = None

    def range_text(self) -> str:
        """Human-readable allowed range, e.g. ``"> 0 (m)"`` or ``"one of central, paper"``."""
        if self.kind is bool:
            return "true or false"
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"<= {self.high:g}")
        text = " and ".join(parts) if parts else "any finite value"
        if self.kind is int:
            text = "an integer " + text
        if self.off is not None:
            text = f"{self.off:g} (off) or {text}"
        return f"{text} ({self.unit})" if self.unit else text

    def check(self, value: object) -> ParameterValue:
        """Return ``value`` converted to :attr:`kind`, or raise :class:`ParameterError`."""
        checked = _coerce(self, value)
        # kind int or float (a bool, whose kind is bool, is an int too)
        if isinstance(checked, (int, float)) and not isinstance(checked, bool):
            if not math.isfinite(checked):
                raise ParameterError(f"{self.key} = {checked!r} is not finite; "
                                     f"allowed: {self.range_text()}")
            too_low = self.low is not None and (
                checked <= self.low if self.low_open else checked < self.low)
            too_high = self.high is not None and checked > self.high
            if (too_low or too_high) and checked != self.off:
                raise ParameterError(f"{self.key} = {checked!r} is out of range; "
                                     f"allowed: {self.range_text()}")
        if self.choices is not None and checked not in self.choices:
            raise ParameterError(f"{self.key} = {checked!r} is not allowed; "
                                 f"allowed: {self.range_text()}")
        return checked


def _coerce(spec: ParameterSpec, value: object) -> ParameterValue:
    wrong = ParameterError(f"{spec.key} must be {_kind_name(spec.kind)}, got "
                           f"{type(value).__name__} {value!r}; allowed: {spec.range_text()}")
    if spec.kind is bool:
        if isinstance(value, bool):
            return value
        raise wrong
    if isinstance(value, bool):
        raise wrong
    if spec.kind is int:
        if isinstance(value, numbers.Integral):
            return int(value)
        if isinstance(value, numbers.Real) and float(value).is_integer():
            return int(math.trunc(value))  # exactly int(value), for any Real
        raise wrong
    if spec.kind is float:
        if isinstance(value, numbers.Real):
            return float(value)
        raise wrong
    if isinstance(value, str):
        return value
    raise wrong


def _kind_name(kind: type[ParameterValue]) -> str:
    return {float: "a number", int: "an integer", bool: "a boolean", str: "a string"}[kind]


def _param(default: _Value, unit: str, description: str,
           **limits: float | tuple[str, ...]) -> _Value:
    """Declare one parameter field: its default plus the spec metadata (``limits``: the
    :class:`ParameterSpec` fields ``low``, ``high``, ``low_open``, ``choices``, ``off``)."""
    return field(default=default, metadata={"unit": unit, "description": description,
                                            **limits})


class _Section:
    """Mixin: validate every field against its spec when the frozen object is built."""

    SECTION = ""
    #: Set by ``@dataclass`` on each section (what :func:`dataclasses.fields` reads).
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        for spec in _section_specs(type(self)):
            name = spec.key.split(".", 1)[1]
            object.__setattr__(self, name, spec.check(getattr(self, name)))


@dataclass(frozen=True)
class BeamParameters(_Section):
    """Euler-Bernoulli link with Kelvin-Voigt material (paper, Table 1)."""

    SECTION = "beam"
    # Bounds: finite and physical, wide enough for every arm from a 1 mm MEMS cantilever to a
    # 1 km boom (the Kane beam is 10 m, the soft arm 0.8 m); docs/model.md, "Parameters".
    length: float = _param(1.0, "m", "link length L", low=1e-3, high=1e3)
    mass_per_length: float = _param(1.0, "kg/m", "mass per unit length rho",
                                    low=1e-6, high=1e5)
    youngs_modulus: float = _param(1.0e6, "Pa", "Young's modulus E", low=1e3, high=1e13)
    second_moment: float = _param(1.48e-3, "m^4", "area moment of the cross-section I (EI = E*I)",
                                  low=1e-24, high=10.0)
    viscosity: float = _param(35.0, "Pa s", "Kelvin-Voigt viscosity eta (damping C = eta/E * K)",
                              low=0.0, high=1e16)
    hub_radius: float = _param(0.075, "m", "hub radius r (the beam root is at x = r)",
                               low=0.0, high=100.0)
    segments: int = _param(8, "", "finite-difference segments n (nodes 0..n, node 0 clamped)",
                           low=MIN_SEGMENTS, high=MAX_SEGMENTS)

    @property
    def flexural_rigidity(self) -> float:
        """EI in N m^2."""
        return self.youngs_modulus * self.second_moment

    @property
    def step(self) -> float:
        """Node spacing h = L / n in m."""
        return self.length / self.segments


@dataclass(frozen=True)
class HubParameters(_Section):
    """Rigid hub the link is clamped to."""

    SECTION = "hub"
    inertia: float = _param(0.0174, "kg m^2", "hub moment of inertia I_H",
                            low=1e-9, high=1e9)


@dataclass(frozen=True)
class MotorParameters(_Section):
    """Armature-controlled DC motor and gearbox (paper, Section 6)."""

    SECTION = "motor"
    # Bounds: from micro-motors (K_m ~ 1 mN m/A, L' ~ 10 uH) to industrial drives, with margin.
    torque_constant: float = _param(0.05, "N m/A", "torque and back-emf constant K_m",
                                    low=1e-6, high=1e3)
    resistance: float = _param(1.2, "ohm", "armature resistance R", low=1e-6, high=1e6)
    inductance: float = _param(0.05, "H", "armature inductance L'", low=1e-9, high=1e3)
    rotor_inertia: float = _param(8.0e-4, "kg m^2", "rotor inertia J_m", low=0.0, high=1e3)
    gear_ratio: float = _param(12.0, "", "gear ratio N (motor speed / hub speed)",
                               low=1e-3, high=1e5)
    load_inertia: float = _param(0.02, "kg m^2",
                                 "rigid load J of the motor-alone model (Fig. 7) only",
                                 low=1e-9, high=1e9)

    @property
    def effective_inertia(self) -> float:
        """J_e = J + N^2 J_m of the motor-alone model (Eq. 35), kg m^2."""
        return self.load_inertia + self.gear_ratio ** 2 * self.rotor_inertia

    @property
    def torque_gain(self) -> float:
        """N K_m: hub torque per ampere and back-emf per hub rad/s."""
        return self.gear_ratio * self.torque_constant


@dataclass(frozen=True)
class ModelOptions(_Section):
    """Discretisation choices (docs/paper-notes.md, items 5 and 9)."""

    SECTION = "model"
    stencil: str = _param("central", "",
                          "root condition: central (w_-1 = w_1, 2nd order) or paper "
                          "(backward difference of Eq. 18, 1st order)", choices=STENCILS)
    geometric_stiffening: bool = _param(True, "",
                                        "include the centrifugal axial-force (foreshortening) "
                                        "stiffening of docs/paper-notes.md, item 9")


# The three extensions (docs/model.md, "Extensions"): each is off by default, and then the
# model is exactly the one without them.  Bounds: finite and physical, from a gram on a MEMS
# cantilever to a tonne on a boom; 0 switches a term off (``off``).


@dataclass(frozen=True)
class PayloadParameters(_Section):
    """Rigid payload at the tip ``x = r + L``: point mass and moment of inertia."""

    SECTION = "payload"
    mass: float = _param(0.0, "kg", "point mass at the tip x = r + L",
                         low=1e-6, high=1e6, off=0.0)
    inertia: float = _param(0.0, "kg m^2", "payload moment of inertia about the vertical axis "
                            "through the tip; it turns with the tip slope",
                            low=1e-12, high=1e9, off=0.0)


@dataclass(frozen=True)
class JointParameters(_Section):
    """Torsional flexibility of the joint (the paper's alpha, Section 2): a spring and damper
    between the gearbox output (motor side, inertia ``N^2 J_m``) and the hub."""

    SECTION = "joint"
    flexible: bool = _param(False, "", "torsional spring and damper between the gearbox output "
                            "(motor side, inertia N^2 J_m) and the hub; false: rigid joint")
    # a small planetary gearbox: 500 N m/rad (the Table 1 arm's joint mode near 17 Hz)
    stiffness: float = _param(500.0, "N m/rad", "torsional stiffness k_j of the flexible joint",
                              low=1e-6, high=1e12)
    damping: float = _param(0.0, "N m s/rad", "torsional damping c_j of the flexible joint",
                            low=1e-12, high=1e9, off=0.0)


@dataclass(frozen=True)
class FrictionParameters(_Section):
    """Bearing and gearbox friction at the gearbox output (hub side of a rigid joint, motor
    side of a flexible one): Coulomb with stiction, plus viscous (docs/model.md, "Friction")."""

    SECTION = "friction"
    coulomb: float = _param(0.0, "N m", "Coulomb (sliding) friction torque T_c at the gearbox "
                            "output", low=1e-9, high=1e6, off=0.0)
    viscous: float = _param(0.0, "N m s/rad", "viscous friction coefficient c_v at the gearbox "
                            "output", low=1e-12, high=1e6, off=0.0)
    stiction: float = _param(0.0, "N m", "breakaway (static friction) torque T_s, at least "
                             "friction.coulomb (0: equal to friction.coulomb)",
                             low=1e-9, high=1e6, off=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stiction != 0.0 and self.stiction < self.coulomb:
            raise ParameterError(
                f"friction.stiction = {self.stiction!r} is below friction.coulomb = "
                f"{self.coulomb!r}; allowed: 0 (equal to friction.coulomb) or >= "
                f"friction.coulomb (N m)")

    @property
    def breakaway(self) -> float:
        """Torque a stuck output must see to break away, ``T_s`` (``T_c`` if unset), N m."""
        return self.stiction if self.stiction != 0.0 else self.coulomb

    @property
    def set_valued(self) -> bool:
        """``True`` if there is a Coulomb or stiction torque (set-valued at zero rate)."""
        return self.breakaway > 0.0


# The rig's sensors and amplifier (docs/simulator.md, "Sensor and actuator models"): they
# change what is measured and how the command reaches the armature, never the model's state.
# Everything is off by default (ideal sensors, an ideal voltage source); 0 switches a term
# off.  Bounds: finite and physical, from a MEMS rig to a crane.


@dataclass(frozen=True)
class SensorParameters(_Section):
    """Encoder, tachometer, strain gauge and current sensor of the rig."""

    SECTION = "sensors"
    encoder_counts: int = _param(0, "", "encoder counts per hub revolution (the published "
                                 "angle is a whole number of counts); 0: ideal angle",
                                 low=4, high=2 ** 30, off=0)
    velocity: str = _param("ideal", "", "hub rate sensor: ideal, or encoder (backward "
                           "difference of the quantised angle over one tick)",
                           choices=VELOCITY_SENSORS)
    angle_noise: float = _param(0.0, "rad", "std of white Gaussian noise on the hub angle "
                                "(added before the encoder quantisation)",
                                low=1e-12, high=1.0, off=0.0)
    velocity_noise: float = _param(0.0, "rad/s", "std of white Gaussian noise on the hub rate",
                                   low=1e-12, high=100.0, off=0.0)
    tip_noise: float = _param(0.0, "m", "std of white Gaussian noise on the tip deflection "
                              "(after the anti-alias filter, as the ADC adds it)",
                              low=1e-12, high=1.0, off=0.0)
    current_noise: float = _param(0.0, "A", "std of white Gaussian noise on the armature "
                                  "current", low=1e-12, high=1e3, off=0.0)
    tip_bias: float = _param(0.0, "m", "constant offset of the tip deflection (strain-gauge "
                             "zero error)", low=-1.0, high=1.0)
    tip_lowpass_hz: float = _param(0.0, "Hz", "cut-off of the first-order anti-alias filter "
                                   "of the tip channel; 0: none", low=1e-3, high=1e6, off=0.0)
    delay_ticks: int = _param(0, "", "a sample is published this many ticks after it was "
                              "taken (stamped with the time it was taken)",
                              low=0, high=MAX_DELAY_TICKS)
    seed: int = _param(0, "", "seed of the noise (PCG64): the same seed and commands give the "
                       "same samples", low=0, high=MAX_SEED)


@dataclass(frozen=True)
class ActuatorParameters(_Section):
    """The amplifier between the command and the armature."""

    SECTION = "actuator"
    mode: str = _param("voltage", "", "voltage: the command is the armature voltage; "
                       "current: a current-mode drive tracks a current command",
                       choices=ACTUATOR_MODES)
    # 250 Hz: half the Nyquist frequency of the default 1 kHz tick (the loop's bound);
    # real drives close their analog loop at 0.5-3 kHz, which needs rate_hz >= 2 f_c here
    current_bandwidth_hz: float = _param(250.0, "Hz", "bandwidth of the current-mode drive's "
                                         "inner loop (first-order response); at most half "
                                         "the tick rate", low=0.1, high=5e4)
    current_limit: float = _param(5.0, "A", "current-mode drive: the current command is "
                                  "clipped to +-current_limit", low=1e-6, high=1e4)
    voltage_resolution: float = _param(0.0, "V", "voltage-mode DAC step (the applied voltage "
                                       "is a whole number of steps); 0: ideal",
                                       low=1e-9, high=100.0, off=0.0)
    delay_ticks: int = _param(0, "", "the command acts this many ticks after it was latched",
                              low=0, high=MAX_DELAY_TICKS)


_SECTIONS = {cls.SECTION: cls for cls in
             (BeamParameters, HubParameters, MotorParameters, ModelOptions, PayloadParameters,
              JointParameters, FrictionParameters, SensorParameters, ActuatorParameters)}


def _section_specs(cls: type[_Section]) -> list[ParameterSpec]:
    specs = []
    for f in dataclasses.fields(cls):
        meta = dict(f.metadata)
        default = f.default
        assert isinstance(default, (bool, int, float, str)), \
            "every section field has a default (_param)"
        specs.append(ParameterSpec(key=f"{cls.SECTION}.{f.name}", default=default,
                                   kind=type(default), unit=meta.pop("unit"),
                                   description=meta.pop("description"), **meta))
    return specs


def parameter_specs() -> dict[str, ParameterSpec]:
    """All model parameter specs by dotted key, in declaration order."""
    return {spec.key: spec for cls in _SECTIONS.values() for spec in _section_specs(cls)}


@dataclass(frozen=True)
class ArmParameters:
    """Complete, validated parameter set of the flexible arm.

    Build it with :meth:`from_mapping`, :func:`load_config` or by replacing sections; every
    section validates itself when built, so an ``ArmParameters`` is always consistent.
    """

    beam: BeamParameters = field(default_factory=BeamParameters)
    hub: HubParameters = field(default_factory=HubParameters)
    motor: MotorParameters = field(default_factory=MotorParameters)
    model: ModelOptions = field(default_factory=ModelOptions)
    payload: PayloadParameters = field(default_factory=PayloadParameters)
    joint: JointParameters = field(default_factory=JointParameters)
    friction: FrictionParameters = field(default_factory=FrictionParameters)
    sensors: SensorParameters = field(default_factory=SensorParameters)
    actuator: ActuatorParameters = field(default_factory=ActuatorParameters)

    def to_flat(self) -> dict[str, ParameterValue]:
        """Return ``{dotted key: value}`` for every parameter."""
        return {key: getattr(getattr(self, key.split(".")[0]), key.split(".")[1])
                for key in parameter_specs()}

    def extreme_keys(self, count: int = 3) -> list[str]:
        """The ``count`` numeric keys farthest from their defaults (in decades), as
        ``"key = value"``: the suspects when a model cannot be built from these values."""
        specs = parameter_specs()
        distance: dict[str, float] = {}
        for key, value in self.to_flat().items():
            default = specs[key].default
            # the float parameters (kind float: a float default, a float value once checked)
            if isinstance(value, float) and isinstance(default, float) \
                    and value > 0 and default > 0 and value != default:
                distance[key] = abs(math.log10(value / default))
        ranked = sorted(distance, key=distance.__getitem__, reverse=True)[:count]
        return [f"{key} = {self.to_flat()[key]:g}" for key in ranked]

    def with_values(self, values: Mapping[str, object]) -> "ArmParameters":
        """Return a copy with the given dotted keys replaced (validated).

        Raises
        ------
        ParameterError
            For an unknown key or an invalid value; the message names the key.
        """
        specs = parameter_specs()
        per_section: dict[str, dict[str, ParameterValue]] = {}
        for key, value in values.items():
            if key not in specs:
                raise ParameterError(_unknown_key_message(key, specs))
            section, name = key.split(".", 1)
            per_section.setdefault(section, {})[name] = specs[key].check(value)
        changes = {section: dataclasses.replace(getattr(self, section), **fields)
                   for section, fields in per_section.items()}
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, data: Mapping[str, object],
                     source: str = "config") -> "ArmParameters":
        """Build from a nested (``{"beam": {"length": 1}}``) or dotted mapping.

        Errors name ``source`` (e.g. the file) as well as the key.
        """
        flat = flatten_mapping(data, source)
        try:
            return cls().with_values(flat)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None


#: Errors of numpy, scipy and float arithmetic that mean "these numbers make no model".
NUMERIC_ERRORS = (ArithmeticError, FloatingPointError, ValueError, np.linalg.LinAlgError)


def build_error(params: ArmParameters, what: str, exc: BaseException) -> ParameterError:
    """The :class:`ParameterError` for a model (``what``) that cannot be built from
    ``params``, naming the keys farthest from their defaults."""
    suspects = params.extreme_keys()
    hint = f"; check {', '.join(suspects)}" if suspects else ""
    reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return ParameterError(f"{what} cannot be built from these parameters ({reason}){hint}")


def _unknown_key_message(key: str, specs: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(specs), n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return (f"unknown parameter '{key}'{hint}; known keys: " + ", ".join(specs))


def flatten_mapping(data: object, source: str = "config",
                    prefix: str = "") -> dict[str, object]:
    """Flatten nested dicts into dotted keys.

    Raises
    ------
    ParameterError
        If ``data`` (or a section of it) is not a mapping.
    """
    if not isinstance(data, Mapping):
        where = f"'{prefix[:-1]}'" if prefix else "the top level"
        raise ParameterError(f"{source}: {where} must be a mapping of keys to values, "
                             f"got {type(data).__name__}")
    flat: dict[str, object] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_mapping(value, source, dotted + "."))
        else:
            flat[dotted] = value
    return flat

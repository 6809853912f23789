"""What a sweep is: the base model, the varied keys, the input or controller, the timing.

A :class:`SweepDefinition` determines every row of a sweep: its :meth:`~SweepDefinition.points`
(a full grid, or joint samples drawn up front from the seed) and the :class:`~viscobeam_ros.
sweep.runner.RunPlan` each run is computed from.  It is written as JSON into the result file's
metadata, so a result file says how it was made and ``--resume`` can check it is continuing
the same sweep.  Keys, SPECs and metadata: docs/studies.md.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import DefinitionError as DefinitionError  # noqa: F401 - re-exported
from ..control.closed_loop import DEFAULT_SETTLING_BAND
from ..control.design import CONTROLLERS, design_class
from ..model.parameters import ArmParameters, ParameterError, ParameterSpec, parameter_specs
from ..sim.signals import SpinUpProfile, TorquePulse, VoltageSquare, VoltageTable
from ..sim.signals import EXCITATIONS
from .runner import Point, RunPlan
from .spec import GridAxis, Spec, SpecError, grid_values, parse_spec, sample_values

#: Prefix of a controller design key (``design.kp``) in ``--vary``.
DESIGN_PREFIX = "design."
#: Most runs one sweep may have.
MAX_RUNS = 10_000_000
#: Version of the JSON layout of :meth:`SweepDefinition.to_dict`.
FORMAT = 1
#: Input signal classes by the name stored in the definition.
SIGNALS = {cls.__name__: cls for cls in (TorquePulse, VoltageSquare, VoltageTable,
                                         SpinUpProfile, *EXCITATIONS.values())}
#: Models a controller can be designed on (``--design-on``).
DESIGN_MODELS = ("nominal", "run")
#: Kinds of parameter a sweep can vary.
VARIABLE_KINDS = (float, int, bool)


@dataclass(frozen=True)
class Vary:
    """One varied key.

    Attributes
    ----------
    key : str
        Dotted model key (``beam.viscosity``) or design key (``design.kp``).
    spec : GridAxis or Distribution
        Its values.
    parameter : ParameterSpec
        The key's spec (kind, unit, range).
    """

    key: str
    spec: Spec
    parameter: ParameterSpec


def known_keys(controller: str | None) -> list[str]:
    """The keys ``--vary`` accepts: every model key, and ``design.*`` with a controller."""
    keys = list(parameter_specs())
    if controller is not None:
        keys += [DESIGN_PREFIX + name for name in design_class(controller).specs()]
    return keys


def parameter_of(key: str, controller: str | None) -> ParameterSpec:
    """The :class:`ParameterSpec` of a ``--vary`` key.

    Raises
    ------
    DefinitionError
        For an unknown key (with the closest known one), or a design key without a
        controller.
    """
    if key.startswith(DESIGN_PREFIX):
        if controller is None:
            raise DefinitionError(f"unknown key '{key}': design keys need --controller "
                                  f"{'|'.join(CONTROLLERS)}")
        specs = design_class(controller).specs()
        name = key[len(DESIGN_PREFIX):]
        if name in specs:
            return dataclasses.replace(specs[name], key=key)
    else:
        specs = parameter_specs()
        if key in specs:
            return specs[key]
    close = difflib.get_close_matches(key, known_keys(controller), n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise DefinitionError(f"unknown key '{key}'{hint}; model keys: "
                          f"{', '.join(parameter_specs())}"
                          + ("; design keys: design.<name> of the controller" if controller
                             else ""))


def make_vary(key: str, text: str, controller: str | None = None) -> Vary:
    """Bind a SPEC to a key and check its values against the key's kind and range.

    Raises
    ------
    DefinitionError
        For an unknown key, a malformed SPEC, a value out of the key's range, or a
        distribution on a key that is not a float.
    """
    key = key.strip()
    where = f"argument --vary {key}={text}"
    parameter = parameter_of(key, controller)
    try:
        spec = parse_spec(text)
    except SpecError as exc:
        raise DefinitionError(f"{where}: {exc}") from None
    if parameter.kind not in VARIABLE_KINDS:
        raise DefinitionError(f"{where}: {key} is a {parameter.kind.__name__} parameter; a "
                              f"sweep varies numbers and booleans (set it with --set)")
    try:
        if isinstance(spec, GridAxis):
            spec = GridAxis(spec.text, tuple(parameter.check(v) for v in spec.values))
        else:
            if parameter.kind is not float:
                kind = "an integer" if parameter.kind is int else "a boolean"
                raise DefinitionError(f"{where}: a distribution needs a real-valued key; {key} "
                                      f"is {kind} (use a list or a range)")
            if spec.name == "uniform":  # bounded support: both ends must be allowed
                parameter.check(spec.first)
                parameter.check(spec.second)
    except ParameterError as exc:
        raise DefinitionError(f"{where}: {exc}") from None
    return Vary(key, spec, parameter)


# -- signals in JSON ---------------------------------------------------------------------------
def signal_to_dict(signal) -> dict | None:
    """An input signal as JSON-able data (``{"type": class name, fields...}``)."""
    if signal is None:
        return None
    data: dict[str, Any] = {"type": type(signal).__name__}
    for f in dataclasses.fields(signal):
        value = getattr(signal, f.name)
        data[f.name] = np.asarray(value, dtype=float).tolist() if isinstance(
            value, np.ndarray) else value
    return data


def signal_from_dict(data: Mapping | None):
    """The signal of :func:`signal_to_dict`."""
    if data is None:
        return None
    cls = SIGNALS[data["type"]]
    values = {f.name: data[f.name] for f in dataclasses.fields(cls)}
    if cls is VoltageTable:
        values = {name: np.asarray(v, dtype=float) for name, v in values.items()}
    return cls(**values)


@dataclass(frozen=True)
class SweepDefinition:
    """Everything that determines the rows of a sweep.

    Attributes
    ----------
    base : mapping of str to value
        Every model key's value before variation (``--config`` and ``--set`` applied).
    varies : tuple of Vary
        The varied keys, in ``--vary`` order.
    duration, dt : float
        Simulated time and step, s.
    signal : input signal, optional
        Open-loop input (:mod:`viscobeam_ros.sim.signals`); exclusive with ``controller``.
    controller : {"pd", "lqg"}, optional
        Closed loop instead, towards ``target`` (rad) with ``design`` (field -> value),
        designed on the base model (``design_on="nominal"``) or on each run's (``"run"``).
    samples : int, optional
        Monte Carlo runs (the varied keys are distributions); ``None`` for a grid.
    seed : int
        Seed of the samples.
    lhs : bool
        Latin hypercube instead of plain Monte Carlo.
    residual_from : float
        Start of the residual-vibration window, s.
    band : float
        Settling band, fraction of the step.
    integrator : str
        Integrator of the open-loop runs (``viscobeam simulate``'s default).
    """

    base: Mapping[str, Any]
    varies: tuple[Vary, ...]
    duration: float
    dt: float
    signal: Any = None
    controller: str | None = None
    target: float | None = None
    design: Mapping[str, Any] = field(default_factory=dict)
    design_on: str = "nominal"
    samples: int | None = None
    seed: int = 0
    lhs: bool = False
    residual_from: float | None = None
    band: float = DEFAULT_SETTLING_BAND
    integrator: str = "auto"

    def __post_init__(self) -> None:
        if (self.signal is None) == (self.controller is None):
            raise DefinitionError("a sweep needs exactly one of an input signal or "
                                  "--controller")
        if self.controller is not None and self.target is None:
            raise DefinitionError("--controller needs --target")
        if self.design_on not in DESIGN_MODELS:
            raise DefinitionError(f"design_on must be one of {', '.join(DESIGN_MODELS)}, got "
                                  f"{self.design_on!r}")
        if not self.varies:
            raise DefinitionError("nothing to vary: give at least one --vary KEY=SPEC")
        keys = [v.key for v in self.varies]
        repeated = sorted({k for k in keys if keys.count(k) > 1})
        if repeated:
            raise DefinitionError(f"argument --vary: {', '.join(repeated)} varied twice")
        grids = [v for v in self.varies if isinstance(v.spec, GridAxis)]
        if self.samples is None:
            if len(grids) != len(self.varies):
                raise DefinitionError("argument --vary: a distribution needs --samples N "
                                      "(Monte Carlo)")
            if self.lhs:
                raise DefinitionError("argument --lhs: needs --samples N and distributions")
            size = math.prod(len(v.spec.values) for v in self.varies)
        else:
            if grids:
                raise DefinitionError(f"argument --samples: every --vary must be a "
                                      f"distribution (grid: {', '.join(v.key for v in grids)})")
            size = self.samples
        if not 1 <= size <= MAX_RUNS:
            raise DefinitionError(f"the sweep has {size} runs; the limit is {MAX_RUNS}")
        if self.residual_from is None:
            object.__setattr__(self, "residual_from", self.duration / 2)

    @property
    def monte_carlo(self) -> bool:
        return self.samples is not None

    @property
    def keys(self) -> tuple[str, ...]:
        """The varied keys, in order (one result column each)."""
        return tuple(v.key for v in self.varies)

    def run_count(self) -> int:
        if self.samples is not None:
            return self.samples
        return math.prod(len(v.spec.values) for v in self.varies)

    def points(self) -> list[Point]:
        """Every run's point: ``run`` index and one value per varied key (grid order with the
        first ``--vary`` slowest, or the samples in draw order)."""
        if self.samples is None:
            combos = grid_values([v.spec for v in self.varies])
        else:
            draws = sample_values([v.spec for v in self.varies], self.samples, self.seed,
                                  self.lhs)
            combos = [tuple(float(x) for x in row) for row in draws]
        return [Point(k, combo) for k, combo in enumerate(combos)]

    def plan(self, traces: str | None = None) -> RunPlan:
        """What each run is computed from (picklable; sent to the workers).

        Raises
        ------
        DefinitionError
            If the base parameters are not valid.
        """
        try:
            params = ArmParameters().with_values(self.base)
        except ParameterError as exc:
            raise DefinitionError(str(exc)) from None
        return RunPlan(params=params, keys=self.keys, duration=self.duration, dt=self.dt,
                       signal=self.signal, controller=self.controller, target=self.target,
                       design=dict(self.design), design_on=self.design_on,
                       residual_from=float(self.residual_from),
                       band=self.band, integrator=self.integrator, traces=traces)

    # -- JSON ----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The definition as JSON-able data (stored in the result file)."""
        return {"format": FORMAT, "base": dict(self.base),
                "vary": [{"key": v.key, "spec": v.spec.text} for v in self.varies],
                "samples": self.samples, "seed": self.seed, "lhs": self.lhs,
                "input": signal_to_dict(self.signal), "controller": self.controller,
                "target": self.target, "design": dict(self.design),
                "design_on": self.design_on, "duration": self.duration, "dt": self.dt,
                "residual_from": self.residual_from, "band": self.band,
                "integrator": self.integrator}

    def to_json(self) -> str:
        """:meth:`to_dict` as compact JSON (floats exact: ``repr`` round-trips)."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SweepDefinition":
        """Rebuild a definition from :meth:`to_dict` data.

        Raises
        ------
        DefinitionError
            If the data is not a definition of this format.
        """
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise DefinitionError("not a viscobeam sweep definition of format "
                                  f"{FORMAT}")
        try:
            controller = data["controller"]
            varies = tuple(make_vary(v["key"], v["spec"], controller) for v in data["vary"])
            return cls(base=dict(data["base"]), varies=varies, duration=data["duration"],
                       dt=data["dt"], signal=signal_from_dict(data["input"]),
                       controller=controller, target=data["target"],
                       design=dict(data["design"]), design_on=data["design_on"],
                       samples=data["samples"],
                       seed=data["seed"], lhs=data["lhs"],
                       residual_from=data["residual_from"], band=data["band"],
                       integrator=data["integrator"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DefinitionError(f"malformed sweep definition: {exc}") from None


def differences(stored: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """Top-level fields in which two :meth:`SweepDefinition.to_dict` data differ."""
    names = sorted(set(stored) | set(current))
    return [name for name in names if stored.get(name) != current.get(name)]

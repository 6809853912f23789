"""The SPEC of ``viscobeam sweep --vary KEY=SPEC``: lists, ranges, distributions; sampling.

A SPEC is a list ``v1,v2,...``, a linear range ``start:stop:count`` (inclusive; ``log:``
prefix for logarithmic spacing) or a distribution ``uniform(a,b)``, ``normal(mu,sigma)``,
``lognormal(mu,sigma)``.  Lists and ranges are grid axes (several make a full grid),
distributions are sampled jointly, up front, from one seeded generator (plain Monte Carlo or
a Latin hypercube).  Grammar and examples: docs/studies.md.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.special import ndtri
from scipy.stats import qmc

from ..errors import SpecError as SpecError  # noqa: F401 - re-exported

#: Most values one grid axis may have (a longer range is refused, not allocated).
MAX_AXIS_VALUES = 1_000_000
#: Distributions of a SPEC and the names of their two parameters.
DISTRIBUTIONS = {"uniform": ("a", "b"), "normal": ("mu", "sigma"),
                 "lognormal": ("mu", "sigma")}
#: Prefix of a logarithmically spaced range.
LOG_PREFIX = "log:"
#: ``name(p1,p2)`` of a distribution.
_CALL = re.compile(r"^\s*([A-Za-z_]+)\s*\((.*)\)\s*$", re.S)
#: Words read as booleans in a list (YAML 1.2 core schema).
_BOOLEANS = {"true": True, "false": False}
#: Smallest probability handed to an inverse CDF (a uniform draw of exactly 0 maps to -inf).
_TINY = float(np.nextafter(0.0, 1.0))


@dataclass(frozen=True)
class GridAxis:
    """Values of a list or range SPEC, in the order given (a grid axis).

    Attributes
    ----------
    text : str
        The SPEC as written.
    values : tuple
        Numbers (float) or booleans.
    """

    text: str
    values: tuple


@dataclass(frozen=True)
class Distribution:
    """A distribution SPEC: ``uniform(a, b)``, ``normal(mu, sigma)`` or ``lognormal(mu, sigma)``
    (``mu`` and ``sigma`` of the logarithm, as ``numpy.random.Generator.lognormal``).

    Attributes
    ----------
    text : str
        The SPEC as written.
    name : str
        One of :data:`DISTRIBUTIONS`.
    first, second : float
        Its two parameters.
    """

    text: str
    name: str
    first: float
    second: float

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Values at probabilities ``u`` in (0, 1) (the inverse CDF), same shape."""
        u = np.asarray(u, dtype=float)
        if self.name == "uniform":
            return self.first + u * (self.second - self.first)
        z = ndtri(np.maximum(u, _TINY))
        value = self.first + self.second * z
        return np.exp(value) if self.name == "lognormal" else value


Spec = GridAxis | Distribution


def parse_spec(text: str) -> Spec:
    """Parse one SPEC (see the module docstring).

    Raises
    ------
    SpecError
        For anything else, naming the SPEC and the expected forms.
    """
    if not isinstance(text, str):
        raise SpecError(f"SPEC must be text, got {type(text).__name__}")
    body = text.strip()
    if not body:
        raise SpecError("empty SPEC; expected v1,v2,..., start:stop:count, log:start:stop:count "
                        "or uniform(a,b) / normal(mu,sigma) / lognormal(mu,sigma)")
    call = _CALL.match(body)
    if call is not None:
        return _distribution(text, call.group(1).lower(), call.group(2))
    if body.lower().startswith(LOG_PREFIX):
        return _range(text, body[len(LOG_PREFIX):], log=True)
    if ":" in body:
        return _range(text, body, log=False)
    return _list(text, body)


def _number(text: str, spec: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SpecError(f"SPEC {spec!r}: {what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise SpecError(f"SPEC {spec!r}: {what} must be a finite number, got {text.strip()!r}")
    return value


def _list(spec: str, body: str) -> GridAxis:
    items = body.split(",")
    if any(not item.strip() for item in items):
        raise SpecError(f"SPEC {spec!r}: empty item in the list v1,v2,...")
    if len(items) > MAX_AXIS_VALUES:
        raise SpecError(f"SPEC {spec!r}: more than {MAX_AXIS_VALUES} values")
    words = [item.strip().lower() for item in items]
    if all(word in _BOOLEANS for word in words):
        return GridAxis(spec, tuple(_BOOLEANS[word] for word in words))
    return GridAxis(spec, tuple(_number(item, spec, "value") for item in items))


def _range(spec: str, body: str, log: bool) -> GridAxis:
    form = f"{LOG_PREFIX if log else ''}start:stop:count"
    parts = body.split(":")
    if len(parts) != 3 or not all(part.strip() for part in parts):
        raise SpecError(f"SPEC {spec!r}: a range is {form} (e.g. "
                        f"{'log:1e5:1e7:5' if log else '0:100:11'})")
    start = _number(parts[0], spec, "start")
    stop = _number(parts[1], spec, "stop")
    try:
        count = int(parts[2])
    except ValueError:
        raise SpecError(f"SPEC {spec!r}: count {parts[2].strip()!r} is not an integer") from None
    if not 2 <= count <= MAX_AXIS_VALUES:
        raise SpecError(f"SPEC {spec!r}: count must be 2 to {MAX_AXIS_VALUES} (one value: "
                        f"write it as a list), got {count}")
    if log:
        if start <= 0.0 or stop <= 0.0:
            raise SpecError(f"SPEC {spec!r}: a log range needs start and stop > 0")
        values = np.geomspace(start, stop, count)
    else:
        values = np.linspace(start, stop, count)
    return GridAxis(spec, tuple(float(v) for v in values))


def _distribution(spec: str, name: str, arguments: str) -> Distribution:
    if name not in DISTRIBUTIONS:
        raise SpecError(f"SPEC {spec!r}: unknown distribution {name!r}; known: "
                        + ", ".join(f"{d}({a},{b})" for d, (a, b) in DISTRIBUTIONS.items()))
    first_name, second_name = DISTRIBUTIONS[name]
    parts = arguments.split(",")
    if len(parts) != 2 or not all(part.strip() for part in parts):
        raise SpecError(f"SPEC {spec!r}: expected {name}({first_name},{second_name})")
    first = _number(parts[0], spec, first_name)
    second = _number(parts[1], spec, second_name)
    if name == "uniform" and not first < second:
        raise SpecError(f"SPEC {spec!r}: uniform(a,b) needs a < b")
    if name != "uniform" and not second > 0.0:
        raise SpecError(f"SPEC {spec!r}: {name}({first_name},{second_name}) needs "
                        f"{second_name} > 0")
    return Distribution(spec, name, first, second)


def grid_values(axes: Sequence[GridAxis]) -> list[tuple]:
    """Every combination of the axes' values, the first axis slowest (a full grid)."""
    combos: list[tuple] = [()]
    for axis in axes:
        combos = [combo + (value,) for combo in combos for value in axis.values]
    return combos


def sample_values(distributions: Sequence[Distribution], samples: int, seed: int,
                  latin_hypercube: bool = False) -> np.ndarray:
    """Joint samples of independent distributions, drawn up front from ``seed``.

    Parameters
    ----------
    distributions : sequence of Distribution
        One per varied key.
    samples : int
        Number of samples (runs).
    seed : int
        Seed of the ``numpy.random.Generator`` (the same seed gives the same samples).
    latin_hypercube : bool
        Stratify with :class:`scipy.stats.qmc.LatinHypercube` instead of plain Monte Carlo.

    Returns
    -------
    ndarray, shape (samples, len(distributions))
    """
    rng = np.random.default_rng(seed)
    d = len(distributions)
    if latin_hypercube:
        u = qmc.LatinHypercube(d=d, rng=rng).random(samples)
    else:
        u = rng.random((samples, d))
    return np.column_stack([dist.ppf(u[:, k]) for k, dist in enumerate(distributions)]) \
        if d else np.empty((samples, 0))

"""The keys a fit varies: :class:`FitKey` (a key's coordinate and search bounds) and
:func:`fit_keys`, which checks that each can be fitted.  docs/identification.md,
"Identification".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ..model.parameters import ArmParameters, ParameterError, parameter_specs

#: A key is searched within its start value times or divided by this factor (and within
#: its allowed range): a fit that needs more starts too far away.
SEARCH_FACTOR = 100.0
#: Keys that act on the noise only, which the fit leaves out of its noise-free prediction.
NOISE_KEYS = ("sensors.angle_noise", "sensors.velocity_noise", "sensors.tip_noise",
              "sensors.current_noise", "sensors.seed")


@dataclass(frozen=True)
class FitKey:
    """A fitted model key and its coordinate: ``value = start * exp(x)`` (``log``) or
    ``start + scale * x``.

    Attributes
    ----------
    key : str
        Dotted model key.
    start : float
        Its value in the base config (SI units).
    log : bool
        Log coordinate (a positive key) or linear.
    scale : float
        Unit of the linear coordinate, in the key's unit.
    low, high : float
        Bounds of the search, in the key's unit.
    """

    key: str
    start: float
    log: bool
    scale: float
    low: float
    high: float

    def value(self, x: float) -> float:
        """The key's value at coordinate ``x``."""
        return self.start * math.exp(x) if self.log else self.start + self.scale * x

    def coordinate(self, value: float) -> float:
        """The coordinate of ``value``."""
        if self.log:
            return math.log(value / self.start)
        return (value - self.start) / self.scale

    @property
    def bounds(self) -> tuple[float, float]:
        """The search bounds as coordinates."""
        return self.coordinate(self.low), self.coordinate(self.high)


def fit_keys(params: ArmParameters, keys: Sequence[str]) -> list[FitKey]:
    """The :class:`FitKey` of each of ``keys`` at ``params``.

    Raises
    ------
    ParameterError
        For an unknown key, one given twice, a key that is not a real number (``int``,
        ``bool`` and text keys are not continuous), a noise key, or a key whose start value
        is 0 and may not be negative (give one with ``--set``).
    """
    specs = parameter_specs()
    values = params.to_flat()
    out = []
    for key in keys:
        if key in (k.key for k in out):
            raise ParameterError(f"--fit names {key} twice")
        if key not in specs:
            params.with_values({key: 0.0})  # raises with the known keys and a suggestion
        spec = specs[key]
        if spec.kind is not float:
            raise ParameterError(f"{key} is not a real-valued key ({spec.kind.__name__}); "
                                 f"only real numbers can be fitted"
                                 + ("; the command delay: --estimate-delay"
                                    if key.endswith("delay_ticks") else ""))
        if key in NOISE_KEYS:
            raise ParameterError(f"{key} is a noise level: it sets the weights, not the "
                                 f"prediction, and cannot be fitted")
        start = float(values[key])
        low = -math.inf if spec.low is None else spec.low
        high = math.inf if spec.high is None else spec.high
        if low >= 0.0:
            if start <= 0.0:
                raise ParameterError(f"{key} starts at {start:g}: a positive key is fitted "
                                     f"in log coordinates from a positive start; give one "
                                     f"with --set {key}=VALUE")
            bottom = start / SEARCH_FACTOR
            if spec.low_open or (spec.off is not None and low > spec.off):
                bottom = max(bottom, low * (1.0 + 1e-12))
            out.append(FitKey(key, start, True, 1.0, max(bottom, low),
                              min(start * SEARCH_FACTOR, high)))
        else:
            scale = abs(start) if start else max(1e-3 * (high - low), 1e-6) \
                if math.isfinite(high - low) else 1.0
            out.append(FitKey(key, start, False, scale,
                              max(low, start - SEARCH_FACTOR * scale),
                              min(high, start + SEARCH_FACTOR * scale)))
    return out

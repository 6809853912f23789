"""State-space model files: ``.npz`` (numpy), ``.mat`` (MATLAB / Octave) and ``.json``.

:func:`save` writes a :class:`~viscobeam_ros.model.statespace.StateSpaceModel`,
:func:`load` reads it back, :func:`save_models` adds a zero-order-hold discretisation
(``Ad``, ``Bd``, ``sample_time``) to the same file.  Formats: docs/model.md.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy.io

from ..errors import ModelFileError as ModelFileError  # noqa: F401 - re-exported
from ..model.arrays import FloatArray
from ..model.statespace import StateSpaceModel
from .files import (MAX_MODEL_FILE_BYTES, InputFileError, atomic_output, error_text,
                    read_input_bytes)

#: File suffixes understood by :func:`save` and :func:`load`.
SUFFIXES = (".npz", ".mat", ".json")
#: Tag written into ``.json`` files and checked on loading.
JSON_FORMAT = "viscobeam_ros.statespace/1"
_MATRICES = ("A", "B", "C", "D")
_NAMES = ("state_names", "input_names", "output_names")
_POINT = ("x_eq", "u_eq")


def _suffix(path: str | Path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"unsupported state-space file suffix {Path(path).suffix!r} of "
                         f"{str(path)!r}; allowed: {', '.join(SUFFIXES)}")
    return suffix


def save(model: StateSpaceModel, path: str | Path) -> None:
    """Write ``model`` to ``path``, format chosen by the suffix.

    ``.npz``
        ``numpy.savez``: arrays ``A, B, C, D, x_eq, u_eq``, the names as string arrays and
        ``dt`` (0 for a continuous model, the convention of MATLAB's ``Ts``).
    ``.mat``
        ``scipy.io.savemat``: the same variables; names as cell arrays, vectors as columns,
        so ``ss(A, B, C, D, dt)`` works in MATLAB / Octave.
    ``.json``
        An object with ``"format"``, the matrices as nested lists (row-major), the names,
        ``x_eq``, ``u_eq`` and ``dt`` (``null`` for continuous).

    Parameters
    ----------
    model : StateSpaceModel
        Model to write.
    path : str or Path
        Destination file; its suffix must be one of :data:`SUFFIXES`.

    Raises
    ------
    ValueError
        For any other suffix (the message names the allowed ones), or a matrix with a
        value that is not finite (nothing is written).
    OSError
        If the file cannot be written (``path`` is then unchanged).
    """
    _write(model, {}, path)


def _write(model: StateSpaceModel, extra: Mapping[str, FloatArray | float],
           path: str | Path) -> None:
    """Write ``model`` and the ``extra`` variables in one pass, atomically (a temporary
    file renamed when complete: a failure leaves no partial file)."""
    suffix = _suffix(path)
    arrays = {name: np.asarray(getattr(model, name)) for name in _MATRICES + _POINT}
    names = {name: list(getattr(model, name)) for name in _NAMES}
    for key, value in {**arrays, **extra}.items():
        if not np.all(np.isfinite(np.asarray(value, dtype=float))):
            raise ValueError(f"{key} holds values that are not finite: not written to {path}")
    dt = 0.0 if model.dt is None else model.dt
    with atomic_output(path, binary=True) as fh:
        if suffix == ".npz":
            # allow_pickle given (its default) so that the type checker does not match the
            # ** entries against it
            np.savez(fh, allow_pickle=True, dt=np.float64(dt), **arrays,
                     **{k: np.array(v, dtype=str) for k, v in names.items()}, **extra)
        elif suffix == ".mat":
            cells = {k: np.array(v, dtype=object) for k, v in names.items()}
            # (a file object, as scipy documents; the stubs name only paths: arg-type)
            scipy.io.savemat(fh, {**arrays, **cells, "dt": dt, **extra},  # type: ignore[arg-type]
                             oned_as="column")
        else:
            data = {"format": JSON_FORMAT, "dt": model.dt,
                    **{k: v.tolist() for k, v in arrays.items()}, **names,
                    **{k: v.tolist() if isinstance(v, np.ndarray) else v
                       for k, v in extra.items()}}
            # allow_nan=False: no bare NaN in a JSON file (refused above already)
            fh.write((json.dumps(data, indent=1, allow_nan=False) + "\n").encode("utf-8"))


def load(path: str | Path) -> StateSpaceModel:
    """Read a model written by :func:`save` (format by suffix).

    Parameters
    ----------
    path : str or Path
        ``.npz``, ``.mat`` or ``.json`` file.

    Returns
    -------
    StateSpaceModel
        The model; ``dt = 0`` in ``.npz`` / ``.mat`` (``null`` in JSON) reads as continuous.

    Raises
    ------
    ModelFileError
        (a ValueError) For an unknown suffix, a file that is not a regular file of at most
        :data:`~viscobeam_ros.io.files.MAX_MODEL_FILE_BYTES`, a damaged file, a missing
        entry or inconsistent shapes; the message names the file.
    """
    suffix = _suffix(path)
    path = Path(path)
    try:
        data = read_input_bytes(path, "state-space file", MAX_MODEL_FILE_BYTES)
    except InputFileError as exc:
        raise ModelFileError(str(exc)) from None
    try:
        return _model(data, suffix, path)
    except ModelFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - numpy, scipy and json on a damaged file
        raise ModelFileError(f"{path}: not a readable {suffix} state-space file "
                             f"({type(exc).__name__}: {error_text(exc, 200)})") from None


def _model(data: bytes, suffix: str, path: Path) -> StateSpaceModel:
    raw, names, dt = _parse(data, suffix, path)
    n, m, p = (len(names[k]) for k in _NAMES)
    shapes = {"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m), "x_eq": (n,), "u_eq": (m,)}
    arrays: dict[str, FloatArray] = {}
    for key, shape in shapes.items():
        array = np.asarray(_required(raw, key, path), dtype=float)
        if len(shape) == 1 or array.size == 0:
            # .mat stores vectors as columns; empty lists lose their shape in JSON
            array = array.reshape(-1) if len(shape) == 1 else array.reshape(shape)
        arrays[key] = array
    # each field by name: a ** of the arrays would be matched against every parameter
    return StateSpaceModel(A=arrays["A"], B=arrays["B"], C=arrays["C"], D=arrays["D"],
                           state_names=tuple(names["state_names"]),
                           input_names=tuple(names["input_names"]),
                           output_names=tuple(names["output_names"]),
                           x_eq=arrays["x_eq"], u_eq=arrays["u_eq"],
                           dt=None if dt == 0.0 else dt)


def _parse(data: bytes, suffix: str,
           path: Path) -> tuple[dict[str, Any], dict[str, list[str]], float]:
    """The entries, the names and ``dt`` of a state-space file's bytes."""
    if suffix == ".npz":
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            raw = {key: npz[key] for key in npz.files}
        names = {k: [str(s) for s in _required(raw, k, path).ravel()] for k in _NAMES}
        dt = float(_required(raw, "dt", path))
    elif suffix == ".mat":
        # (a file object, as scipy documents; the stubs name only paths: arg-type)
        raw = scipy.io.loadmat(io.BytesIO(data))  # type: ignore[arg-type]
        names = {k: _mat_strings(_required(raw, k, path)) for k in _NAMES}
        dt = float(np.asarray(_required(raw, "dt", path)).ravel()[0])
    else:
        raw = json.loads(data.decode("utf-8"))
        if not isinstance(raw, dict) or raw.get("format") != JSON_FORMAT:
            raise ModelFileError(f"{path}: not a state-space JSON file (expected \"format\": "
                                 f"\"{JSON_FORMAT}\")")
        names = {k: [str(s) for s in _required(raw, k, path)] for k in _NAMES}
        dt = _required(raw, "dt", path)
        dt = 0.0 if dt is None else float(dt)
    return raw, names, dt


def _required(data: Mapping[str, Any], key: str, path: Path) -> Any:
    if key not in data:
        raise ModelFileError(f"{path}: missing entry {key!r}")
    return data[key]


def _mat_strings(cell: np.ndarray) -> list[str]:
    """Names from a MATLAB cell array (object array of 1-element string arrays)."""
    out = []
    for item in np.asarray(cell, dtype=object).ravel():
        item = np.asarray(item).ravel()
        out.append(str(item[0]) if item.size else "")
    return out


def save_models(model: StateSpaceModel, discrete: StateSpaceModel | None,
                path: Path) -> None:
    """Write the continuous model, plus ``Ad``/``Bd`` of ``discrete`` if given, to ``path``.

    The continuous model is written by :func:`save` (so
    :func:`load` still reads it back, with ``dt = 0`` / ``null``:
    continuous); the discrete matrices are added to the same file as ``Ad`` (n, n),
    ``Bd`` (n, m) and their zero-order-hold sample time ``sample_time`` (s).  ``C``, ``D``,
    the names and the operating point are shared by both models.

    Parameters
    ----------
    model : StateSpaceModel
        Continuous-time model.
    discrete : StateSpaceModel or None
        Its discretisation (:func:`~viscobeam_ros.model.statespace.discretize`), or ``None``.
    path : Path
        Destination; the suffix (one of :data:`SUFFIXES`) picks
        the format.

    Raises
    ------
    ValueError
        For an unknown suffix, or a matrix with a value that is not finite (nothing is
        written).
    TypeError
        If ``discrete`` has no sample time (``dt`` is ``None``), as ``float(None)`` did.
    OSError
        If the file cannot be written (``path`` is then unchanged, no partial file left).
    """
    extra: dict[str, FloatArray | float] = {}
    if discrete is not None:
        if discrete.dt is None:
            raise TypeError(f"the discrete model to write to {path} has no sample time")
        extra = {"Ad": np.asarray(discrete.A), "Bd": np.asarray(discrete.B),
                 "sample_time": float(discrete.dt)}
    _write(model, extra, path)

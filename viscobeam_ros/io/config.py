"""YAML in and out: model configs, ``--set`` overrides, and every YAML file the package writes.

One library (``ruamel.yaml``, YAML 1.2: ``1e6`` is a number) reads, and one generator
(:func:`render_yaml`) writes: ``config/default.yaml``, the simulator's ``config/params.yaml``
and the params files handed to the nodes.  Keys and ranges: docs/model.md, docs/simulator.md.
"""

from __future__ import annotations

import functools
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from ..errors import ConfigError
from ..model.parameters import ArmParameters, ParameterError, parameter_specs
from .files import MAX_CONFIG_BYTES, InputFileError, read_input_text

#: Key of a node's section in a ROS params file that matches every node, in any namespace.
ALL_NODES = "/**"
#: Key under a node's section that holds its parameters (ROS params-file format).
ROS_PARAMETERS = "ros__parameters"
#: Indentation of one nesting level, spaces.
INDENT = 2
#: Name of the package (its share directory holds ``config/``).
PACKAGE = "viscobeam_ros"
#: Deepest nesting of mappings and sequences accepted in a YAML file read (a config nests
#: 2 levels, a ROS params file 4); deeper documents are refused, never recursed into.
MAX_YAML_DEPTH = 32
#: Most mapping keys, sequence items and scalars visited in a YAML document (aliases count
#: each time they are used, so "billion laughs" documents are refused, not expanded).
MAX_YAML_NODES = 1_000_000


@dataclass(frozen=True)
class YamlEntry:
    """One key of a YAML mapping for :func:`render_yaml`.

    Attributes
    ----------
    key : str
        Mapping key.
    value : scalar, tuple of YamlEntry, mapping or list
        A bool, int, float, str or ``None`` (written by :func:`yaml_scalar`), the entries of a
        nested mapping (a tuple of :class:`YamlEntry`, or a plain mapping), or a list
        (a block sequence of any of these).
    comments : tuple of str
        Comment lines written above the key (without the ``#``).
    """

    key: str
    value: Any
    comments: tuple[str, ...] = ()


#: Characters a YAML double-quoted scalar must not hold literally (C1 controls, DEL, BOM,
#: line and paragraph separators, surrogates): written as ``\uXXXX`` escapes.
_YAML_UNPRINTABLE = re.compile("[\x7f-\x9f\u2028\u2029\ufeff\ufffe\uffff\ud800-\udfff]")
#: Keys written without quotes: identifiers, dotted names and ROS node patterns (``/**``).
_PLAIN_KEY = re.compile(r"[A-Za-z_/][A-Za-z0-9_./*+-]*\Z")
#: Types written by :func:`yaml_scalar` (``None`` too).
_SCALARS = (str, bool, int, float)
#: Plain words that YAML 1.1 readers (yaml-cpp, libyaml) take for booleans or null.
_YAML_WORDS = frozenset({"y", "n", "yes", "no", "on", "off", "true", "false", "null"})


def yaml_scalar(value: Any) -> str:
    """``value`` as a YAML scalar read back with the same type by ``ruamel.yaml``, by rcl's
    params-file parser and by yaml-cpp (floats always carry a ``.``, strings are
    double-quoted with JSON escapes, so any text round-trips; ``None`` is ``null``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        if math.isnan(value):
            return ".nan"
        mantissa, sep, exponent = repr(value).partition("e")
        if "." not in mantissa:
            mantissa += ".0"
        if sep and exponent[0] not in "+-":
            exponent = "+" + exponent
        return mantissa + (sep + exponent if sep else "")
    text = json.dumps(str(value), ensure_ascii=False)
    return _YAML_UNPRINTABLE.sub(lambda m: f"\\u{ord(m[0]):04x}", text)


@functools.lru_cache(maxsize=1024)
def yaml_key(key: str) -> str:
    """A mapping key: plain if YAML cannot read it as anything but that string, else quoted."""
    if _PLAIN_KEY.match(key) and key.lower() not in _YAML_WORDS:
        return key
    return yaml_scalar(key)


def render_yaml(entries: Sequence[YamlEntry] | Mapping[str, Any] | list[Any],
                header: Sequence[str] = ()) -> str:
    """The one YAML writer of the package: block mappings and sequences, with comments.

    Parameters
    ----------
    entries : sequence of YamlEntry, mapping, or list
        Top-level keys in order (a plain mapping: its items, without comments), or a list
        (a top-level sequence).  Values are scalars, nested mappings (tuples of
        :class:`YamlEntry` or plain mappings) or lists; an empty mapping or list is written
        ``{}`` or ``[]``.
    header : sequence of str
        Comment lines at the top of the file (without the ``#``).

    Returns
    -------
    str
        The document, ending with a newline.

    Notes
    -----
    Fast enough to be rewritten often (a bag's ``metadata.yaml`` at every commit of the
    recorder: ~0.4 ms for four topics and one file, 25 times less than ``ruamel.yaml``).
    """
    lines = [f"# {line}".rstrip() for line in header]
    if isinstance(entries, list):
        _emit_items(entries, "", lines)
    else:
        _emit_mapping(entries, "", "", lines)
    return "\n".join(lines) + "\n"


def _emit_items(items: list[Any], pad: str, lines: list[str]) -> None:
    """Append the items of a block sequence, each ``- `` at ``pad``."""
    if not items:
        lines.append(f"{pad}[]")
    for item in items:
        if _is_mapping(item):
            _emit_mapping(item, pad + "- ", pad + "  ", lines)
        else:
            _emit_value(f"{pad}-", item, pad, lines)


def _is_mapping(value: Any) -> bool:
    """Whether ``value`` is a non-empty mapping (plain, or a tuple of :class:`YamlEntry`)."""
    return bool(value) and (isinstance(value, (dict, Mapping)) or (
        isinstance(value, tuple) and isinstance(value[0], YamlEntry)))


def _emit_mapping(entries: Sequence[YamlEntry] | Mapping[str, Any], first: str, pad: str,
                  lines: list[str]) -> None:
    """Append the block mapping ``entries``; its first line starts with ``first`` (a list
    item's ``- ``), the others with ``pad``."""
    items: Iterable[tuple[str, Any]]
    comments: dict[int, tuple[str, ...]]
    if isinstance(entries, Mapping):
        items, comments = entries.items(), {}
    else:
        items = ((e.key, e.value) for e in entries)
        comments = {i: e.comments for i, e in enumerate(entries) if e.comments}
    lead = first
    for index, (key, value) in enumerate(items):
        for line in comments.get(index, ()):
            lines.append(f"{lead}# {line}".rstrip())
            lead = pad
        head = f"{lead}{yaml_key(key)}:"
        lead = pad
        _emit_value(head, value, pad, lines)


def _emit_value(head: str, value: Any, pad: str, lines: list[str]) -> None:
    """Append ``head`` (``key:`` or ``-``) with ``value``, nested blocks indented by
    :data:`INDENT` past ``pad``."""
    if value is None or isinstance(value, _SCALARS):
        lines.append(f"{head} {yaml_scalar(value)}")
    elif _is_mapping(value):
        lines.append(head)
        inner = pad + " " * INDENT
        _emit_mapping(value, inner, inner, lines)
    elif isinstance(value, list) and value:
        lines.append(head)
        _emit_items(value, pad + " " * INDENT, lines)
    elif isinstance(value, (list, Mapping, tuple)):
        lines.append(f"{head} {'[]' if isinstance(value, list) else '{}'}")
    else:
        lines.append(f"{head} {yaml_scalar(value)}")


def dotted_entries(values: Mapping[str, Any],
                   comments: Mapping[str, Sequence[str]] | None = None) -> tuple[YamlEntry, ...]:
    """Group dotted keys (``beam.length``) into nested :class:`YamlEntry` mappings.

    Keys keep their order; a key without a dot stays at the top level.  ``comments`` maps a
    dotted key to the comment lines written above it.
    """
    comments = comments or {}
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *heads, leaf = key.split(".")
        for head in heads:
            node = node.setdefault(head, {})
        node[leaf] = (key, value)

    def build(node: dict[str, Any]) -> tuple[YamlEntry, ...]:
        out = []
        for name, child in node.items():
            if isinstance(child, dict):
                out.append(YamlEntry(name, build(child)))
            else:
                key, value = child
                out.append(YamlEntry(name, value, tuple(comments.get(key, ()))))
        return tuple(out)

    return build(tree)


def ros_params_file(node: str, values: Mapping[str, Any],
                    comments: Mapping[str, Sequence[str]] | None = None,
                    header: Sequence[str] = ()) -> str:
    """A ROS 2 params file giving ``node`` the dotted ``values``.

    Parameters
    ----------
    node : str
        The node's key: its name, or :data:`ALL_NODES` for every node in every namespace.
    values : mapping of str to scalar
        Parameter values by (dotted) name.
    comments : mapping of str to sequence of str, optional
        Comment lines above a parameter.
    header : sequence of str, optional
        Comment lines at the top.
    """
    body = (YamlEntry(ROS_PARAMETERS, dotted_entries(values, comments)),)
    return render_yaml((YamlEntry(node, body),), header)


def model_params_yaml(params: ArmParameters, node: str = ALL_NODES) -> str:
    """A ROS params file setting every model key of ``params`` for ``node`` (default: every
    node), so that one file gives the simulator and the LQG controller the same plant."""
    return ros_params_file(node, params.to_flat())


def render_config_yaml(params: ArmParameters | None = None,
                       header: Sequence[str] | None = None) -> str:
    """A documented model config with every key, its unit and range (``config/default.yaml``).

    Parameters
    ----------
    params : ArmParameters, optional
        Values to write (default: the defaults).
    header : sequence of str, optional
        Comment lines on top (default: how the file was generated).
    """
    params = params or ArmParameters()
    if header is None:
        header = ("viscobeam_ros model parameters (SI units).",
                  "Generated from viscobeam_ros/model/parameters.py, the one source of truth:",
                  "  python -c 'from viscobeam_ros.io.config import render_config_yaml; "
                  "print(render_config_yaml(), end=\"\")'",
                  "Any key may be overridden on the command line: --set beam.viscosity=0")
    notes = {key: (f"{spec.description}; allowed: {spec.range_text()}",)
             for key, spec in parameter_specs().items()}
    return render_yaml(dotted_entries(params.to_flat(), notes), header)


def config_folders() -> list[Path]:
    """Where the shipped config files are, in search order: the ament share directory (a
    colcon install), the pip data directory (``<prefix>/share``), the source tree."""
    folders = []
    try:
        from ament_index_python.packages import get_package_share_directory
        folders.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except (ImportError, LookupError, OSError, ValueError):  # not installed through ament
        pass
    folders.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    folders.append(Path(__file__).resolve().parents[2] / "config")
    return folders


def find_config(name: str | Path) -> Path:
    """A config file by path, or a shipped one by name (``soft_arm.yaml``).

    Returns ``name`` itself if it exists (or is absolute), else the first shipped file of
    that name in :func:`config_folders`, else ``name`` unchanged (reading it then names it
    in the error).
    """
    given = Path(name).expanduser()
    if given.exists() or given.is_absolute():
        return given
    for folder in config_folders():
        if (folder / given).is_file():
            return folder / given
    return given


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _yaml() -> YAML:
    """A safe YAML 1.2 loader (pure Python, so behaviour does not depend on the C library)."""
    return YAML(typ="safe", pure=True)


def read_yaml_text(text: str, source: str) -> Any:
    """Parse YAML ``text``; errors become :class:`ConfigError` naming ``source``.

    Documents nested deeper than :data:`MAX_YAML_DEPTH` (or too deep for the parser's
    recursion), with more than :data:`MAX_YAML_NODES` nodes, or referring to themselves
    through an alias are refused.
    """
    try:
        data = _yaml().load(text)
    except YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{source} is not valid YAML: {first}") from None
    except RecursionError:
        raise ConfigError(f"{source}: YAML nested deeper than {MAX_YAML_DEPTH} levels") \
            from None
    except (ValueError, TypeError, OverflowError) as exc:  # a scalar the constructor refuses
        raise ConfigError(f"{source} is not valid YAML: {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())}") from None
    _check_shape(data, source)
    return data


def _check_shape(data: Any, source: str) -> None:
    """Refuse a parsed document nested too deeply, too large, or cyclic (see
    :func:`read_yaml_text`).  Iterative: nothing here can exhaust the stack."""
    stack: list[tuple[Any, int, tuple[int, ...]]] = [(data, 1, ())]
    visited = 0
    while stack:
        node, depth, parents = stack.pop()
        visited += 1
        if visited > MAX_YAML_NODES:
            raise ConfigError(f"{source}: YAML document with more than {MAX_YAML_NODES} "
                              f"nodes (counting every use of an alias)")
        if isinstance(node, dict):
            children = list(node.keys()) + list(node.values())
        elif isinstance(node, (list, tuple)):
            children = list(node)
        else:
            continue
        if depth > MAX_YAML_DEPTH:
            raise ConfigError(f"{source}: YAML nested deeper than {MAX_YAML_DEPTH} levels")
        if id(node) in parents:
            raise ConfigError(f"{source}: YAML alias that refers to itself")
        inner = parents + (id(node),)
        stack.extend((child, depth + 1, inner) for child in children)


def load_config(path: str | Path | None = None,
                overrides: Iterable[str] = ()) -> ArmParameters:
    """Read a YAML config (or the defaults) and apply ``KEY=VALUE`` overrides.

    Parameters
    ----------
    path : str or Path, optional
        YAML file with the keys of :func:`~viscobeam_ros.model.parameters.parameter_specs`;
        ``None`` uses the defaults.
    overrides : iterable of str
        ``"beam.viscosity=0"`` style strings, applied after the file.

    Raises
    ------
    ConfigError
        For a missing, unreadable, non-regular or too large file (:data:`~viscobeam_ros.io.
        files.MAX_CONFIG_BYTES`), a file that is not UTF-8 or not valid YAML (or nested too
        deeply).
    ParameterError
        For an unknown key or an invalid value.
    """
    params = ArmParameters()
    if path is not None:
        path = Path(path)
        try:
            text = read_input_text(path, "config file", MAX_CONFIG_BYTES)
        except InputFileError as exc:
            raise ConfigError(str(exc)) from None
        data = read_yaml_text(text, f"config file {path}")
        params = ArmParameters.from_mapping(data if data is not None else {}, str(path))
    return params.with_values(parse_overrides(overrides))


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; values are read as YAML 1.2 scalars (``1e-3``, ``true``).

    Raises
    ------
    ParameterError
        For an item without ``=`` or without a key.
    """
    values: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ParameterError(f"override '{item}' is not of the form KEY=VALUE")
        value: Any = text
        if text.strip():
            try:
                value = read_yaml_text(text, f"override '{item}'")
            except ConfigError:
                value = text
        if isinstance(value, (dict, list)) or value is None:
            value = text  # not a scalar: keep the text, the spec check names the key
        if isinstance(value, str) and _is_number(value):
            value = float(value)  # "nan", "inf": numbers, refused by the range check by name
        values[key] = value
    return values


def params_file_values(path: str | Path, node: str) -> dict[str, Any]:
    """The parameters a ROS params file gives the node ``node`` (fully qualified name).

    Sections are matched as rcl matches them: a key is a node path, possibly nested (``arm1:
    {viscobeam_simulator: ...}``) and with the wildcards ``/**`` (any number of namespace
    tokens) and ``*`` (one token); later sections win.  Nested parameter names come back
    dotted (``beam.length``).

    Raises
    ------
    ConfigError
        For a file that cannot be read or parsed (the message names it).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read params file {path}: {exc.strerror}") from None
    data = read_yaml_text(text, f"params file {path}") or {}
    values: dict[str, Any] = {}
    target = [t for t in node.split("/") if t]

    def flatten(tree: Mapping[str, Any], prefix: str = "") -> None:
        for key, value in tree.items():
            if isinstance(value, Mapping):
                flatten(value, f"{prefix}{key}.")
            else:
                values[prefix + str(key)] = value

    def walk(tree: Any, tokens: list[str]) -> None:
        if not isinstance(tree, Mapping):
            return
        for key, value in tree.items():
            if key == ROS_PARAMETERS:
                if _node_path_matches(tokens, target) and isinstance(value, Mapping):
                    flatten(value)
            else:
                walk(value, tokens + [t for t in str(key).split("/") if t])

    walk(data, [])
    return values


def _node_path_matches(pattern: list[str], tokens: list[str]) -> bool:
    """rcl's node-path match: ``**`` any number of tokens, ``*`` exactly one."""
    if not pattern:
        return not tokens
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_node_path_matches(rest, tokens[i:]) for i in range(len(tokens) + 1))
    return bool(tokens) and head in ("*", tokens[0]) and _node_path_matches(rest, tokens[1:])

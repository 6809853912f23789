"""Property-based tests (hypothesis) of every input surface of the command line.

Surfaces: parameter values and types through ``--set`` and YAML configs (any scalar, any
nested shape, any bytes), voltage CSV content, every numeric option (any text), and the
bytes of recordings for ``plot`` / ``export`` (random bytes, mutations of a real MCAP file,
sqlite3 bag and CSV).  The property, for every example: a clear refusal naming the input
(exit status 2, exactly one error line on stderr, no traceback), or a result that is finite
and energy-consistent (every CSV value finite; for ``simulate`` the relative energy residual
of the summary below :data:`RESIDUAL_BOUND`); never an exception escaping, a hang (each
call runs under a watchdog) or a non-finite output.

Example counts are CI-sized (:data:`PROPERTY`: 25-40 examples, no deadline, no example
database); a few subprocess checks run the real console script.
"""

import dataclasses
import io
import json
import math
import re
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from ruamel.yaml import YAML

from cli_helpers import read_columns
from recordings import write_run
from viscobeam_ros.cli import main as cli, options
from viscobeam_ros.io.config import parse_overrides
from viscobeam_ros.model.parameters import MAX_SEGMENTS, parameter_specs
from viscobeam_ros.sim.simulator import ENERGY_RESIDUAL_BOUND

#: Settings of every property: CI-sized, reproducible from the printed example, no files.
PROPERTY = settings(max_examples=30, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
#: Watchdog of one in-process call, s (a short run takes well under a second).
CALL_TIMEOUT = 120.0
#: A short run: 10 steps of 1 ms with the energy-conserving implicit midpoint rule, whose
#: discrete energy balance holds to its iteration tolerance (1e-6 of each state's range;
#: measured: below 1e-9 relative for the defaults, 1.5e-5 at 1026 segments).  The bound is
#: the package's own power-balance bound, above which every run warns.
SHORT = ["--duration", "0.01", "--integrator", "midpoint"]
RESIDUAL_BOUND = ENERGY_RESIDUAL_BOUND
SPECS = parameter_specs()
#: Most beam segments drawn for the runs (building and stepping n = 4096 takes tens of
#: seconds; the full range is covered by the refusal examples).
RUN_SEGMENTS = 24


def call(*argv):
    """``main(argv)`` in a watchdog thread, output captured; ``(status, stdout, stderr)``."""
    outcome = {}

    def target():
        out, err = io.StringIO(), io.StringIO()
        real = sys.stdout, sys.stderr
        sys.stdout, sys.stderr = out, err
        try:
            outcome["status"] = cli.main([str(a) for a in argv])
        finally:
            sys.stdout, sys.stderr = real
        outcome["out"], outcome["err"] = out.getvalue(), err.getvalue()

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(CALL_TIMEOUT)
    assert not thread.is_alive(), f"viscobeam {' '.join(map(str, argv))} hung"
    return outcome["status"], outcome["out"], outcome["err"]


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines()
            if ": note: " not in line and ": warning: " not in line]


def check_refusal_or_result(status, out, err, names, csv=None, gaps=False) -> bool:
    """The property; returns ``True`` for an accepted input (after checking its output).

    ``gaps``: the CSV may have empty cells (``export``: a quantity not known yet), but
    every time and every value written is finite.
    """
    assert "Traceback" not in err, err
    if status != 0:
        assert status == 2, err
        lines = error_lines(err)
        assert len(lines) == 1 and ": error: " in lines[0], err
        assert any(str(name) in lines[0] for name in names), (names, lines[0])
        assert csv is None or not Path(csv).exists()  # nothing written
        return False
    assert error_lines(err) == [], err
    if csv is not None:
        for name, values in read_columns(csv).items():
            written = values[~np.isnan(values)] if gaps and name != "t" else values
            assert np.all(np.isfinite(written)), name
    match = re.search(r"relative residual (\S+)", out)
    if match:
        assert float(match.group(1)) < RESIDUAL_BOUND, out
    return True


# -- parameter values and types ---------------------------------------------------------------
def in_range(spec) -> st.SearchStrategy:
    """Values a key accepts: its whole declared range (every range has finite physical
    bounds), beam segments only up to :data:`RUN_SEGMENTS`."""
    if spec.choices is not None:
        return st.sampled_from(spec.choices)
    if spec.kind is bool:
        return st.booleans()
    if spec.kind is int:
        return st.integers(spec.low, min(spec.high, RUN_SEGMENTS))
    return st.floats(spec.low, spec.high, exclude_min=spec.low_open) | st.just(spec.default)


#: Anything a user could type after ``KEY=``: YAML 1.2 scalars, collections, junk.
ANY_TEXT = st.one_of(
    st.floats().map(repr), st.integers(-10 ** 30, 10 ** 30).map(str), st.booleans().map(str),
    st.text(max_size=20),
    st.sampled_from(["[1, 2]", "{a: 1}", "~", "null", "1e400", "-.inf", ".nan", "0x10",
                     "1_000", "yes", "'1.0'", "!!binary x", "&a [*a]", "[" * 100, "1e-320"]))


def _slow(key: str, text: str) -> bool:
    """``True`` for a valid number of segments above :data:`RUN_SEGMENTS` (slow to run)."""
    if key != "beam.segments":
        return False
    value = parse_overrides([f"k={text}"])["k"]
    return isinstance(value, (int, float)) and RUN_SEGMENTS < value <= MAX_SEGMENTS


def set_item(key: str) -> st.SearchStrategy:
    spec = SPECS[key]
    value = in_range(spec).map(lambda v: ("true" if v else "false") if isinstance(v, bool)
                               else repr(v) if isinstance(v, float) else str(v))
    anything = ANY_TEXT.filter(lambda text: not _slow(key, text))
    return st.tuples(st.just(key), st.one_of(value, value, anything))


SET_ITEMS = st.lists(st.sampled_from(sorted(SPECS)).flatmap(set_item), min_size=1,
                     max_size=3)


@PROPERTY
@given(items=SET_ITEMS)
def test_set_any_value_of_any_key(tmp_path, items):
    csv = tmp_path / "run.csv"
    csv.unlink(missing_ok=True)
    argv = ["simulate", "--torque-pulse", "0.5,0.005", *SHORT, "--output", csv]
    for key, text in items:
        argv += ["--set", f"{key}={text}"]
    check_refusal_or_result(*call(*argv), ["--set", *SPECS], csv)


@PROPERTY
@given(key=st.sampled_from([k for k, s in SPECS.items() if s.kind is float]),
       data=st.data())
def test_set_any_in_range_value(tmp_path, key, data):
    # values anywhere in a key's declared range, the extremes included (hypothesis favours
    # them): a finite, energy-consistent run, or the model's refusal naming the keys
    value = data.draw(in_range(SPECS[key]), label="value")
    csv = tmp_path / "run.csv"
    csv.unlink(missing_ok=True)
    check_refusal_or_result(*call("simulate", "--torque-pulse", "0.5,0.005", *SHORT,
                                  "--output", csv, "--set", f"{key}={value!r}"),
                            ["--set", *SPECS], csv)


# -- configs: YAML shapes and bytes ------------------------------------------------------------
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 20, 10 ** 20),
                    st.floats(), st.text(max_size=10))
SHAPES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                      max_leaves=12)


def section(name: str) -> st.SearchStrategy:
    keys = [k.split(".", 1)[1] for k in SPECS if k.startswith(name + ".")]
    values = {k: in_range(SPECS[f"{name}.{k}"]) for k in keys}
    shaped = [k for k in keys if k != "segments"]  # any shape, but no slow segment count
    return (st.dictionaries(st.sampled_from(shaped), SHAPES, max_size=3)
            | st.fixed_dictionaries({}, optional=values))


CONFIGS = st.one_of(SHAPES, st.fixed_dictionaries(
    {}, optional={name: section(name) for name in ("beam", "hub", "motor", "model")}))


def yaml_text(data) -> str:
    stream = io.StringIO()
    YAML(typ="safe", pure=True).dump(data, stream)
    return stream.getvalue()


@PROPERTY
@given(data=CONFIGS)
def test_config_of_any_shape(tmp_path, data):
    config, csv = tmp_path / "arm.yaml", tmp_path / "run.csv"
    csv.unlink(missing_ok=True)
    config.write_text(yaml_text(data))
    check_refusal_or_result(*call("simulate", "--torque-pulse", "0.5,0.005", *SHORT,
                                  "--config", config, "--output", csv), [config, *SPECS], csv)


@PROPERTY
@given(data=st.binary(max_size=600) | st.text(max_size=200).map(str.encode))
def test_config_of_any_bytes(tmp_path, data):
    config, csv = tmp_path / "arm.yaml", tmp_path / "run.csv"
    csv.unlink(missing_ok=True)
    config.write_bytes(data)
    check_refusal_or_result(*call("simulate", "--torque-pulse", "0.5,0.005", *SHORT,
                                  "--config", config, "--output", csv), [config, *SPECS], csv)


# -- voltage tables ----------------------------------------------------------------------------
CELLS = st.one_of(st.floats(-1e3, 1e3).map(repr), st.floats().map(repr), st.just(""),
                  st.text(alphabet="0123456789.e-+,inf na", max_size=8))
ROWS = st.lists(st.lists(CELLS, min_size=1, max_size=3).map(",".join), max_size=6)
HEADERS = st.sampled_from(["t,voltage", "voltage,t", "t,voltage,x", "t", "time,volts", ""])


@PROPERTY
@given(header=HEADERS, rows=ROWS, ending=st.sampled_from(["\n", "\r\n"]))
def test_voltage_table_of_any_content(tmp_path, header, rows, ending):
    table, csv = tmp_path / "volts.csv", tmp_path / "run.csv"
    csv.unlink(missing_ok=True)
    table.write_text(ending.join([header, *rows]) + ending)
    check_refusal_or_result(*call("simulate", "--voltage-csv", table, *SHORT,
                                  "--output", csv), [table], csv)


# -- numeric options, any text -----------------------------------------------------------------
NUMBER_TEXT = st.one_of(
    st.text(max_size=12), st.floats().map(repr), st.floats().map(lambda v: f"{v:g}"),
    st.integers(-10 ** 25, 10 ** 25).map(str), st.decimals(allow_nan=True).map(str),
    st.sampled_from(["1e400", "-0", "nan", "  5 ", "1_0", "\u0663", "0x10", "1e-320",
                     "5e-324", "1,2", "spinup:1,2"]))
#: (subcommand words before the option, option, value check of an accepted value).
OPTIONS = [
    (["simulate", "--torque-pulse", "1,1"], "--duration", options.duration_type),
    (["simulate", "--torque-pulse", "1,1", "--duration", "1"], "--dt", options.step_type),
    (["simulate", "--torque-pulse", "1,1", "--duration", "1"], "--substeps",
     options.substeps_type),
    (["simulate", "--duration", "1"], "--torque-pulse", None),
    (["simulate", "--duration", "1"], "--voltage-square", None),
    (["simulate", "--duration", "1"], "--hub-angle-profile", None),
    (["control", "--controller", "pd", "--duration", "1"], "--target", options.angle_type),
    (["control", "--controller", "pd", "--target", "1", "--duration", "1"], "--band", None),
    (["control", "--controller", "pd", "--target", "1", "--duration", "1"],
     "--residual-from", None),
    (["statespace", "--output", "m.json"], "--omega", options.rate_type),
    (["statespace", "--output", "m.json"], "--dt", options.step_type),
    (["demo"], "--duration", None),
    (["demo"], "--real-time-factor", None),
    (["demo"], "--domain-id", None),
    (["demo"], "--target", options.angle_type),
    (["plot", "run.csv"], "--title", None),
]


@pytest.fixture
def parse_only(monkeypatch):
    """Commands that stop after parsing: ``{option dest: value}`` of the last call."""
    seen = {}

    def stub(args):
        seen.clear()
        seen.update(vars(args))
        return 0

    load = cli.load_command
    monkeypatch.setattr(cli, "load_command",
                        lambda entry: dataclasses.replace(load(entry), run=stub))
    return seen


@PROPERTY
@given(case=st.sampled_from(OPTIONS), text=NUMBER_TEXT)
def test_numeric_option_any_text(parse_only, case, text):
    words, option, check = case
    status, out, err = call(*words, option, text)
    if check_refusal_or_result(status, out, err, [option]):
        value = parse_only[option.lstrip("-").replace("-", "_")]
        parts = (dataclasses.astuple(value) if dataclasses.is_dataclass(value)
                 else value if isinstance(value, tuple) else (value,))
        assert all(math.isfinite(v) for v in parts if isinstance(v, float)), value
        if check is not None:
            assert check(text) == value  # the same bounds, parsed again


@PROPERTY
@given(omega=NUMBER_TEXT, dt=NUMBER_TEXT)
def test_statespace_any_omega_and_dt_text(tmp_path, omega, dt):
    path = tmp_path / "m.json"
    path.unlink(missing_ok=True)
    status, out, err = call("statespace", "--output", path, "--omega", omega, "--dt", dt)
    if check_refusal_or_result(status, out, err, ["--omega", "--dt", "argument"]):
        data = json.loads(path.read_text())  # strict: a bare NaN does not parse
        for key in ("A", "B", "Ad", "Bd"):
            assert np.all(np.isfinite(np.asarray(data[key], dtype=float))), key


# -- recordings for plot and export ------------------------------------------------------------
@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    """Bytes of a real small MCAP file, sqlite3 bag file and run CSV."""
    root = tmp_path_factory.mktemp("recordings")
    write_run(root / "m", n=12)
    write_run(root / "s", n=12, storage="sqlite3")
    csv = root / "run.csv"
    csv.write_text("t,theta,omega,tip_deflection,voltage,current\n"
                   + "".join(f"{0.001 * k!r},{0.01 * k!r},0.5,1e-3,2.0,0.1\n"
                             for k in range(12)))
    return {".mcap": (root / "m" / "m_0.mcap").read_bytes(),
            ".db3": (root / "s" / "s_0.db3").read_bytes(), ".csv": csv.read_bytes()}


def mutated(data: bytes) -> st.SearchStrategy:
    """Bit flips, overwritten bytes, truncations and insertions of ``data``."""
    n = len(data)
    flip = st.tuples(st.integers(0, n - 1), st.integers(0, 7)).map(
        lambda p: data[:p[0]] + bytes([data[p[0]] ^ (1 << p[1])]) + data[p[0] + 1:])
    put = st.tuples(st.integers(0, n - 1), st.binary(min_size=1, max_size=8)).map(
        lambda p: data[:p[0]] + p[1] + data[p[0] + len(p[1]):])
    cut = st.integers(0, n).map(lambda k: data[:k])
    insert = st.tuples(st.integers(0, n), st.binary(min_size=1, max_size=8)).map(
        lambda p: data[:p[0]] + p[1] + data[p[0]:])
    return st.one_of(flip, put, cut, insert)


@PROPERTY
@given(data=st.data(), suffix=st.sampled_from([".mcap", ".db3", ".csv"]),
       command=st.sampled_from(["export", "export", "plot"]))
def test_recording_bytes_random_or_damaged(tmp_path, originals, data, suffix, command):
    content = data.draw(st.one_of(st.binary(max_size=300), mutated(originals[suffix]),
                                  mutated(originals[suffix])), label="content")
    source, out = tmp_path / f"rec{suffix}", tmp_path / "out.csv"
    png = source.with_suffix(".png")
    for stale in (out, png):
        stale.unlink(missing_ok=True)
    source.write_bytes(content)
    argv = [command, source] + (["--output", out] if command == "export" else [])
    status, stdout, err = call(*argv)
    accepted = check_refusal_or_result(status, stdout, err, [source],
                                       out if command == "export" else None, gaps=True)
    if accepted and command == "plot":
        assert png.stat().st_size > 0


# -- the real console script ---------------------------------------------------------------
def _script() -> list[str]:
    exe = Path(sys.executable).with_name("viscobeam")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "viscobeam_ros.cli.main"]


@pytest.mark.parametrize("argv,needle", [
    (["statespace", "--dt", "1e100", "--output", "m.json"], "--dt"),
    (["simulate", "--config", "/dev/zero", "--torque-pulse", "1,1", "--duration", "1"],
     "/dev/zero"),
    (["plot", "noise.mcap"], "noise.mcap"),
    (["simulate", "--torque-pulse", "1,1", "--duration", "1", "--set",
      f"beam.segments={MAX_SEGMENTS + 1}"], "beam.segments"),
])
def test_console_script_refuses_in_one_line(tmp_path, argv, needle):
    (tmp_path / "noise.mcap").write_bytes(bytes(range(256)) * 4)
    proc = subprocess.run(_script() + argv, cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "m.json").exists()

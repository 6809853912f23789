"""Tests of :mod:`viscobeam_ros.io.files` and of every reader and writer built on it.

Reading: a FIFO, a character device and a directory are refused at once (a FIFO without a
writer would block ``open()`` for ever without ``O_NONBLOCK``), sizes are limited, UTF-8
errors are named.  Writing: a failure in the middle (ENOSPC injected into the writer) leaves
neither a partial destination nor a temporary file, and an existing destination unchanged.
"""

import errno
import json
import os
import threading

import numpy as np
import pytest

from viscobeam_ros.errors import ConfigError
from viscobeam_ros.io import config, files, modelfiles, tables
from viscobeam_ros.io.files import (InputFileError, atomic_output, check_input, read_input_text,
                                    write_text_atomic)
from viscobeam_ros.io.runs import read_run
from viscobeam_ros.io.tables import RunLogError, read_table, write_table
from viscobeam_ros.model import statespace
from viscobeam_ros.model.parameters import ArmParameters, ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import InputError
from viscobeam_ros.viz import render
from viscobeam_ros.viz.spec import Curve, Panel

#: A watchdog for the tests that would block for ever on the old code: generous, since a
#: refusal takes microseconds.
BLOCK_TIMEOUT = 20.0


def no_block(call, *args):
    """Run ``call(*args)`` in a thread; fail (instead of hanging) if it blocks."""
    outcome = {}

    def target():
        try:
            outcome["value"] = call(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            outcome["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(BLOCK_TIMEOUT)
    assert not thread.is_alive(), f"{call.__name__} blocked on its input"
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.csv"
    os.mkfifo(path)
    return path


# -- reading --------------------------------------------------------------------------------
def test_a_fifo_is_refused_without_blocking(fifo):
    with pytest.raises(InputFileError, match="FIFO"):
        no_block(read_input_text, fifo, "config file", 100)
    for reader, error in ((config.load_config, ConfigError), (read_run, RunLogError),
                          (tables.read_voltage_table, InputError)):
        with pytest.raises(error, match=f"{fifo}.*FIFO"):
            no_block(reader, fifo)


def test_a_device_and_a_directory_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="/dev/zero: it is a character device"):
        no_block(config.load_config, "/dev/zero")
    with pytest.raises(ConfigError, match="it is a directory"):
        config.load_config(tmp_path)
    with pytest.raises(InputFileError, match="character device"):
        check_input("/dev/null", "bag storage file", 10)


def test_size_limit_names_the_file_and_the_limit(tmp_path, monkeypatch):
    path = tmp_path / "big.yaml"
    path.write_text("beam:\n  length: 1.0\n" + "# padding\n" * 100)
    monkeypatch.setattr(config, "MAX_CONFIG_BYTES", 100)
    with pytest.raises(ConfigError, match=r"big.yaml is 1020 bytes, more than the 100 bytes "
                                          r"limit of a config file"):
        config.load_config(path)


def test_the_config_limit_allows_the_shipped_files_with_room():
    for name in ("default.yaml", "params.yaml", "soft_arm.yaml", "kane.yaml", "lab_arm.yaml"):
        assert config.find_config(name).stat().st_size * 20 < files.MAX_CONFIG_BYTES


def test_non_utf8_is_named_with_the_byte_and_offset(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"beam:\n  length: \xff\xfe\n")
    with pytest.raises(ConfigError, match=r"latin1.yaml is not UTF-8 text: byte 0xff at "
                                          r"offset 16"):
        config.load_config(path)
    table = tmp_path / "t.csv"
    table.write_bytes(b"t,voltage\n0,1\n1,\xe9\n")
    with pytest.raises(RunLogError, match=r"t.csv is not UTF-8 text: byte 0xe9 at offset 16"):
        read_table(table)


@pytest.mark.parametrize("text,needle", [
    ("{" * 5000 + "}" * 5000, "nested deeper than 32"),
    ("a:" + " [" * 40 + " ]" * 40, "nested deeper than 32"),
    ("a: &x [*x]", "refers to itself"),
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
     + "".join(f"{c}: &{c} [" + ", ".join([f"*{p}"] * 10) + "]\n"
               for p, c in zip("abcdef", "bcdefg")), "more than 1000000 nodes"),
    ("a: 2001-13-45", "not valid YAML"),
])
def test_yaml_shapes_that_would_recurse_or_explode_are_refused(tmp_path, text, needle):
    path = tmp_path / "shape.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        config.load_config(path)


def test_an_override_too_deep_for_yaml_is_kept_as_text_and_refused_by_name():
    with pytest.raises(ParameterError, match="beam.length"):
        ArmParameters().with_values(config.parse_overrides(["beam.length=" + "[" * 5000]))


def test_a_table_is_read_into_float64_columns_with_empty_cells_nan(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("t,a\r\n0,1.5\r\n\r\n1,\r\n")
    header, data = read_table(path)
    assert header == ["t", "a"]
    assert data.dtype == np.float64 and data.shape == (2, 2)
    assert data[0].tolist() == [0.0, 1.5] and np.isnan(data[1, 1])


def test_a_table_row_of_the_wrong_length_names_its_line(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("t,a\n0,1\n1,2,3\n")
    with pytest.raises(RunLogError, match="line 3 has 3 cells"):
        read_table(path)


def test_state_space_files_refuse_non_regular_and_damaged_input(tmp_path, fifo):
    model = statespace.linearize(ArmSystem(ArmParameters(), "torque"))
    for suffix in modelfiles.SUFFIXES:
        path = tmp_path / f"m{suffix}"
        modelfiles.save(model, path)
        assert np.array_equal(modelfiles.load(path).A, model.A)
        data = bytearray(path.read_bytes())
        path.write_bytes(bytes(data[: len(data) // 2]))
        with pytest.raises(modelfiles.ModelFileError, match=f"m{suffix}"):
            modelfiles.load(path)
    pipe = tmp_path / "pipe.json"
    os.mkfifo(pipe)
    with pytest.raises(modelfiles.ModelFileError, match="FIFO"):
        no_block(modelfiles.load, pipe)


# -- writing --------------------------------------------------------------------------------
def test_atomic_output_replaces_only_when_complete(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(path) as fh:
            fh.write("new, half")
            raise RuntimeError("producer failed")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    write_text_atomic(path, "new")
    assert path.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_atomic_output_keeps_the_umask_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


class FullDisk:
    """A file object standing in for the real one that fails with ENOSPC after ``room``
    bytes: what a full disk does to ``write``."""

    def __init__(self, fh, room: int) -> None:
        self._fh, self._room = fh, room

    def write(self, data):
        if len(data) > self._room:
            self._fh.write(data[: self._room])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._fh.write(data)

    def __getattr__(self, name):
        return getattr(self._fh, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()


@pytest.fixture
def full_disk(monkeypatch):
    """Make every writer of the package hit ENOSPC after 100 bytes."""
    real = files.os.fdopen

    def fdopen(fd, mode="r", *args, **kwargs):
        fh = real(fd, mode, *args, **kwargs)
        return FullDisk(fh, 100) if "w" in mode else fh

    monkeypatch.setattr(files.os, "fdopen", fdopen)


def _panel():
    t = np.linspace(0.0, 1.0, 50)
    return Panel("y [m]", (Curve(t, np.sin(t), "sin"),))


@pytest.mark.parametrize("writer,name", [
    (lambda p: write_table(p, {"t": np.arange(1000.0), "x": np.ones(1000)}), "run.csv"),
    (lambda p: render.save(render.build_figure([_panel()], "title"), p), "plot.png"),
    (lambda p: modelfiles.save_models(statespace.linearize(ArmSystem(ArmParameters())), None,
                                      p), "m.json"),
    (lambda p: modelfiles.save_models(statespace.linearize(ArmSystem(ArmParameters())), None,
                                      p), "m.npz"),
    (lambda p: modelfiles.save_models(statespace.linearize(ArmSystem(ArmParameters())), None,
                                      p), "m.mat"),
    (lambda p: write_text_atomic(p, json.dumps({"k": list(range(100))})), "summary.json"),
])
def test_a_full_disk_leaves_no_partial_file(tmp_path, full_disk, writer, name):
    path = tmp_path / name
    with pytest.raises(OSError) as info:
        writer(path)
    assert info.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary one


def test_non_finite_matrices_are_never_written(tmp_path):
    model = statespace.linearize(ArmSystem(ArmParameters()))
    bad = statespace.StateSpaceModel(**{**model.__dict__, "A": np.full_like(model.A, np.nan)})
    for suffix in modelfiles.SUFFIXES:
        with pytest.raises(ValueError, match="not finite"):
            modelfiles.save(bad, tmp_path / f"m{suffix}")
    assert list(tmp_path.iterdir()) == []


def test_one_error_tree_per_concern(tmp_path):
    """Every error of the package is a ViscobeamError of its concern: a YAML syntax error is
    a ConfigError (not a ParameterError), a bag's a BagError (not the CSV's RunLogError)."""
    from viscobeam_ros import errors
    bad = tmp_path / "bad.yaml"
    bad.write_text("beam: [1, 2\n")
    with pytest.raises(errors.ConfigError) as err:
        config.load_config(bad)
    assert not isinstance(err.value, ParameterError)
    with pytest.raises(errors.BagError) as err:
        read_run(tmp_path)                     # a directory without metadata.yaml
    assert not isinstance(err.value, RunLogError)
    for name in dir(errors):
        value = getattr(errors, name)
        if isinstance(value, type) and issubclass(value, Exception):
            assert issubclass(value, errors.ViscobeamError), name

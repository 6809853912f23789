"""The command line's answers to bad files, bad options, corrupt recordings and failures.

Each case of issue 10's lists (files, options, corrupt recordings, the entry-point guard,
atomic outputs) as the user meets it: ``main([...])`` in-process, a one-line refusal with
exit status 2 naming the input, or a result with a note; never a traceback, a hang, or a
file with non-finite numbers.  Calls that used to block run under a watchdog thread.
"""

import errno
import json
import os
import random
import re
import threading

import numpy as np
import pytest

from cli_helpers import assert_usage_error, read_columns, run
from recordings import NS, float_cdr, joint_cdr, write_run
from viscobeam_ros.cli import base, main as cli, options
from viscobeam_ros.cli import simulate as simulate_command
from viscobeam_ros.cli import statespace as statespace_command
from viscobeam_ros.io import files
from viscobeam_ros.io.rosbag2.writer import BagWriter, qos
from viscobeam_ros.io.runs import DEFAULT_TOPICS
from viscobeam_ros.io.topics import RECORDED_TYPES
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.ros import parameters as node_parameters

PULSE = ["simulate", "--torque-pulse", "0.55,0.02", "--duration", "0.05"]
CONTROL = ["control", "--controller", "pd", "--target", "1"]
#: Watchdog of the calls that blocked for ever before (a refusal takes milliseconds).
BLOCK_TIMEOUT = 30.0


def run_bounded(capsys, *argv):
    """:func:`cli_helpers.run` in a thread; fails instead of hanging if the command blocks."""
    outcome = {}
    thread = threading.Thread(target=lambda: outcome.update(status=cli.main(
        [str(a) for a in argv])), daemon=True)
    thread.start()
    thread.join(BLOCK_TIMEOUT)
    assert not thread.is_alive(), f"viscobeam {' '.join(map(str, argv))} blocked"
    out, err = capsys.readouterr()
    return outcome["status"], out, err


def assert_note(status, out, err, *needles):
    """Exit 0, no error, every ``needles`` in a ``note:`` line."""
    assert status == 0, err
    assert "Traceback" not in err and "error" not in err, err
    notes = [line for line in err.splitlines() if ": note: " in line]
    for needle in needles:
        assert any(needle in line for line in notes), (needle, err)


# -- files ----------------------------------------------------------------------------------
def test_non_utf8_config(capsys, tmp_path):
    config = tmp_path / "latin1.yaml"
    config.write_bytes(b"beam:\n  length: \xff\xfe\n")
    assert_usage_error(*run(capsys, *PULSE, "--config", config), str(config), "UTF-8",
                       "offset 16")


def test_deeply_nested_config(capsys, tmp_path):
    config = tmp_path / "deep.yaml"
    config.write_text("{" * 5000 + "}" * 5000)
    assert_usage_error(*run(capsys, *PULSE, "--config", config), str(config), "nested")


def test_config_from_a_device_is_refused(capsys):
    assert_usage_error(*run_bounded(capsys, *PULSE, "--config", "/dev/zero"), "/dev/zero",
                       "character device")


@pytest.mark.parametrize("argv", [
    PULSE + ["--config", "{fifo}.yaml"],
    ["simulate", "--voltage-csv", "{fifo}.csv", "--duration", "1"],
    ["plot", "{fifo}.csv", "--output", "{tmp}/p.png"],
    ["export", "{fifo}.mcap", "--output", "{tmp}/e.csv"],
], ids=["config", "voltage-csv", "plot", "export"])
def test_a_fifo_is_refused_instead_of_blocking(capsys, tmp_path, argv):
    fifo = tmp_path / "pipe"
    words = [a.format(fifo=fifo, tmp=tmp_path) for a in argv]
    os.mkfifo(next(w for w in words if w.startswith(str(fifo))))
    assert_usage_error(*run_bounded(capsys, *words), str(fifo), "FIFO")


def test_a_fifo_inside_a_bag_is_refused(capsys, tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=5)
    (bag / "run_0.mcap").unlink()
    os.mkfifo(bag / "run_0.mcap")
    assert_usage_error(*run_bounded(capsys, "plot", bag, "--output", tmp_path / "p.png"),
                       "run_0.mcap", "FIFO")


# -- options ---------------------------------------------------------------------------------
@pytest.mark.parametrize("argv,option", [
    (PULSE + ["--substeps", "1000000"], "--substeps"),
    (CONTROL + ["--duration", "1e308"], "--duration"),
    (CONTROL + ["--duration", "1e12"], "--duration"),
    (CONTROL + ["--duration", "1e-9"], "--duration"),
    (CONTROL + ["--duration", "0.0005"], "--duration"),
    (CONTROL + ["--duration", "1", "--dt", "1e-308"], "--dt"),
    (CONTROL + ["--duration", "0.1", "--band", "2"], "--band"),
    (CONTROL + ["--duration", "0.1", "--band", "1"], "--band"),
    (CONTROL + ["--duration", "1e5", "--dt", "1e-6"], "--duration"),
    (["statespace", "--omega", "1e200", "--output", "m.json"], "--omega"),
    (["statespace", "--omega", "1e308", "--output", "m.json"], "--omega"),
    (["statespace", "--dt", "1e100", "--output", "m.json"], "--dt"),
    (["statespace", "--dt", "1e200", "--output", "m.json"], "--dt"),
    (["statespace", "--dt", "1e308", "--output", "m.json"], "--dt"),
    (["simulate", "--torque-pulse", "1e300,1", "--duration", "1"], "--torque-pulse"),
    (["simulate", "--voltage-square", "6,1e300", "--duration", "1"], "--voltage-square"),
    (["simulate", "--hub-angle-profile", "spinup:1e200,15", "--duration", "1"],
     "--hub-angle-profile"),
    (CONTROL[:-1] + ["1e300", "--duration", "1"], "--target"),
    (["demo", "--duration", "1e300"], "--duration"),
    (["demo", "--real-time-factor", "1e-20"], "--real-time-factor"),
    (["demo", "--real-time-factor", "0.01", "--duration", "3600"], "--real-time-factor"),
    (["demo", "--domain-id", "99999999999999999999"], "--domain-id"),
    (["plot", "x.csv", "--title", "x" * 1000], "--title"),
    (["plot", "x.csv", "--title", "two\nlines"], "--title"),
])
def test_option_out_of_its_bounds(capsys, tmp_path, monkeypatch, argv, option):
    monkeypatch.chdir(tmp_path)
    assert_usage_error(*run(capsys, *argv), option)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_statespace_sample_time_whose_matrices_overflow_is_refused_with_a_reason():
    # --dt is bounded at the CLI; the model itself also refuses (the right depth)
    from viscobeam_ros.model import statespace
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    model = statespace.linearize(ArmSystem(ArmParameters()))
    for dt in (1e100, 1e200, 1e308):
        with pytest.raises(ValueError, match="not finite in float64"):
            statespace.discretize(model, dt)
    with pytest.raises(ValueError, match="theta_dot = 1e\\+200"):
        statespace.linearize(ArmSystem(ArmParameters()), omega=1e200)


def test_statespace_at_the_largest_bounds_writes_finite_matrices(capsys, tmp_path):
    path = tmp_path / "m.json"
    status, out, err = run(capsys, "statespace", "--omega", str(options.MAX_RATE), "--dt",
                           str(options.MAX_STEP), "--output", path)
    assert status == 0, err
    assert err == ""
    data = json.loads(path.read_text())  # strict JSON: a bare NaN would not even parse here
    assert np.all(np.isfinite(data["Ad"])) and np.all(np.isfinite(data["Bd"]))


def test_the_substeps_bound_is_the_nodes():
    spec = node_parameters.ros_parameters()["substeps"].spec
    assert spec.high == options.MAX_SUBSTEPS


def test_the_input_bounds_are_the_nodes_command_limits():
    # one table (model/limits.py) for both: the CLI refuses what the node refuses
    from viscobeam_ros.model import limits
    params = node_parameters.ros_parameters()
    assert params["voltage_limit"].spec.high == limits.MAX_VOLTAGE
    assert params["disturbance_limit"].spec.high == limits.MAX_TORQUE
    angle = params["initial_angle"].spec
    assert angle.high == -angle.low == limits.MAX_ANGLE
    assert options.angle_type(str(limits.MAX_ANGLE)) == limits.MAX_ANGLE


@pytest.mark.parametrize("option, bound", [("--voltage-square", "MAX_VOLTAGE"),
                                           ("--torque-pulse", "MAX_TORQUE")])
def test_the_cli_inputs_stop_at_the_table_s_bound(capsys, option, bound):
    from viscobeam_ros.model import limits
    high = getattr(limits, bound)
    status, _, err = run(capsys, "simulate", option, f"{2 * high:g},1", "--duration", "0.01")
    assert status == 2 and f"<= {high:g}" in err, err


def test_demo_outdir_that_cannot_be_created(capsys, monkeypatch):
    from viscobeam_ros.cli import demo
    # the processes must never start: fail the test if the launcher is reached
    monkeypatch.setattr(demo, "_report", lambda *a: pytest.fail("demo ran"))
    assert_usage_error(*run(capsys, "demo", "--outdir", "/proc/x", "--domain-id", "1"),
                       "--outdir", "/proc/x")


def test_plot_title_is_plain_text(capsys, tmp_path):
    table = tmp_path / "run.csv"
    table.write_text("t,theta\n0,0\n1,1\n")
    status, out, err = run(capsys, "plot", table, "--title", "$x^$ and $\\alpha$")
    assert status == 0, err
    assert (tmp_path / "run.png").stat().st_size > 1000


# -- corrupt recordings ------------------------------------------------------------------------
def _one_byte_float_bag(path):
    with BagWriter(path) as bag:
        ids = {name: bag.add_topic(f"/{name}", RECORDED_TYPES[name], [qos()])
               for name in DEFAULT_TOPICS}
        for k in range(20):
            bag.write(ids["joint_states"], NS + k * 1000, joint_cdr(k, k * 1_000_000))
            bag.write(ids["tip_deflection"], NS + k * 1000 + 1,
                      b"\x00" if k == 3 else float_cdr(1e-3 * k))


def test_a_one_byte_float64_message_is_left_out_with_a_note(capsys, tmp_path):
    bag = tmp_path / "run"
    _one_byte_float_bag(bag)
    assert_note(*run(capsys, "plot", bag), "1 messages of /tip_deflection could not be decoded")
    out = tmp_path / "e.csv"
    assert_note(*run(capsys, "export", bag, "--output", out), "could not be decoded")
    tip = read_columns(out)["tip_deflection"]
    assert tip.size == 20 and np.isfinite(tip).all()  # the bad one: the nearest good sample


def test_metadata_with_a_message_count_that_is_not_a_number(capsys, tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=10)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("message_count: 10", 'message_count: "x"'))
    for argv in (["plot", bag], ["export", bag, "--output", tmp_path / "e.csv"]):
        assert_usage_error(*run(capsys, *argv), str(bag), "damaged")
    assert not (tmp_path / "e.csv").exists()


def test_mcap_with_flipped_bytes_is_read_or_refused_never_an_exception(capsys, tmp_path):
    write_run(tmp_path / "good", n=30)
    data = (tmp_path / "good" / "good_0.mcap").read_bytes()
    rng = random.Random(10)  # fixed: the same 40 damaged files on every run
    target = tmp_path / "bad.mcap"
    seen = set()
    for _ in range(40):
        damaged = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
        target.write_bytes(bytes(damaged))
        status, out, err = run_bounded(capsys, "export", target, "--output",
                                       tmp_path / "e.csv")
        seen.add(status)
        assert status in (0, 2) and "Traceback" not in err, err
        lines = [line for line in err.splitlines() if ": note: " not in line]
        assert len(lines) == (1 if status else 0), err
        if status == 0:
            assert np.isfinite(read_columns(tmp_path / "e.csv")["t"]).all()
    assert seen == {0, 2}  # some survive the damage, some are refused


@pytest.mark.parametrize("rows,note", [
    ("0,1\n1,inf\n2,3\n", "1 infinite values of theta"),
    ("0,1\n1,1e308\n2,-1e308\n", "2 values of theta beyond"),
    ("0,1\ninf,1\n2,3\n", "1 rows without a finite time"),
    ("0,1\n1e308,1\n-1e308,3\n", "2 values of t beyond"),
])
def test_csv_with_infinite_or_huge_values_is_plotted_with_a_note(capsys, tmp_path, rows, note):
    table = tmp_path / "run.csv"
    table.write_text("t,theta\n" + rows)
    assert_note(*run(capsys, "plot", table), note)
    assert (tmp_path / "run.png").stat().st_size > 1000


def test_csv_without_a_finite_time_is_refused(capsys, tmp_path):
    table = tmp_path / "run.csv"
    table.write_text("t,theta\nnan,1\ninf,2\n")
    assert_usage_error(*run(capsys, "plot", table), str(table), "finite time")


# -- entry-point guard -----------------------------------------------------------------------
def test_an_unexpected_exception_is_one_line_and_status_1(capsys, monkeypatch):
    def broken(args):
        raise KeyError("something nobody expected")

    monkeypatch.setattr(simulate_command, "model_parameters", broken)
    monkeypatch.delenv(base.DEBUG_VARIABLE, raising=False)
    status, out, err = run(capsys, *PULSE)
    assert status == 1
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("viscobeam simulate: error: unexpected KeyError")
    assert "something nobody expected" in lines[0] and "VISCOBEAM_DEBUG=1" in lines[0]

    monkeypatch.setenv(base.DEBUG_VARIABLE, "1")
    status, out, err = run(capsys, *PULSE)
    assert status == 1
    assert "Traceback" in err and "broken" in err
    assert err.splitlines()[-1].startswith("viscobeam simulate: error: unexpected KeyError")


def test_a_parameter_error_escaping_a_command_is_an_input_error(capsys, monkeypatch):
    def refuse(args):
        raise ParameterError("beam.length: out of its physical range")

    monkeypatch.setattr(statespace_command, "model_parameters", refuse)
    assert_usage_error(*run(capsys, "statespace", "--output", "m.json"), "beam.length")


# -- outputs written atomically ---------------------------------------------------------------
def test_a_full_disk_leaves_no_partial_csv_and_one_line(capsys, tmp_path, monkeypatch):
    real = files.os.fdopen

    def fdopen(fd, mode="r", *args, **kwargs):
        fh = real(fd, mode, *args, **kwargs)
        if "w" in mode:
            write = fh.write

            def limited(data):
                if fh.tell() + len(data) > 2000:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                return write(data)
            fh.write = limited
        return fh

    monkeypatch.setattr(files.os, "fdopen", fdopen)
    target = tmp_path / "run.csv"
    assert_usage_error(*run(capsys, *PULSE, "--output", target), "--output", str(target),
                       "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_an_existing_output_survives_a_failed_write(capsys, tmp_path, monkeypatch):
    target = tmp_path / "run.csv"
    target.write_text("t\n0\n")

    def fail(path, columns):
        with files.atomic_output(path) as fh:
            fh.write("t\n")
            raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(simulate_command, "write_table", fail)
    assert_usage_error(*run(capsys, *PULSE, "--output", target), "--output")
    assert target.read_text() == "t\n0\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_outputs_are_regular_files_only(capsys, tmp_path):
    fifo = tmp_path / "out.csv"
    os.mkfifo(fifo)
    assert_usage_error(*run_bounded(capsys, *PULSE, "--output", fifo), "--output",
                       "not a regular file")


# -- a voltage table whose header names a column twice (issue 22, item 9) ----------------------
@pytest.mark.parametrize("header, repeated, places", [
    ("t,voltage,t", "t", "1, 3"), ("voltage,t,voltage", "voltage", "1, 3"),
    ("t,t,voltage", "t", "1, 2")])
@pytest.mark.parametrize("command", [
    ["simulate", "--duration", "0.01"],
    ["sweep", "--duration", "0.01", "--vary", "beam.viscosity=1,2", "--workers", "0",
     "--output", "r.csv"]], ids=["simulate", "sweep"])
def test_a_voltage_table_naming_a_column_twice_is_refused(capsys, tmp_path, monkeypatch,
                                                          header, repeated, places, command):
    monkeypatch.chdir(tmp_path)
    table = tmp_path / "volts.csv"
    table.write_text(header + "\n0,1,2\n1,3,4\n")
    assert_usage_error(*run(capsys, *command, "--voltage-csv", table), "--voltage-csv",
                       str(table), f"column {repeated!r} 2 times (columns {places})")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["volts.csv"]  # nothing written


def test_a_voltage_table_with_a_further_column_is_still_read(capsys, tmp_path):
    table = tmp_path / "volts.csv"
    table.write_text("t,voltage,note\n0,1,7\n1,3,8\n")
    status, out, err = run(capsys, "simulate", "--duration", "0.01", "--voltage-csv", table)
    assert status == 0 and "voltage table (2 breakpoints)" in out, err


# -- reproduce on a full disk (issue 22, item 5) -----------------------------------------------
class _FullAfter:
    """``os.fdopen`` whose files after the first ``files`` cannot take a byte (ENOSPC)."""

    def __init__(self, files):
        self.files, self.real = files, os.fdopen

    def __call__(self, fd, mode="r", *args, **kwargs):
        fh = self.real(fd, mode, *args, **kwargs)
        if "w" in mode:
            self.files -= 1
            if self.files < 0:
                def full(data):
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                fh.write = full
        return fh


@pytest.mark.parametrize("room, exists, left", [
    (0, False, "nothing written; removed the directory {outdir} it had created"),
    (0, True, "nothing written to {outdir}"),
    (2, False, "wrote fig3_pulse.png, fig3_pulse.csv in {outdir} before it")])
def test_reproduce_on_a_full_disk_is_one_line_and_leaves_no_empty_folder(
        capsys, tmp_path, monkeypatch, room, exists, left):
    outdir = tmp_path / "figures"
    if exists:
        outdir.mkdir()
    monkeypatch.setattr(files.os, "fdopen", _FullAfter(room))
    status, out, err = run(capsys, "reproduce", "--quick", "--figure", "3", "--figure", "7",
                           "--outdir", outdir)
    monkeypatch.undo()
    failed = outdir / ("fig7_motor.png" if room else "fig3_pulse.png")
    assert status == 2 and err.count("\n") == 1, err
    assert err == (f"viscobeam reproduce: error: cannot write {failed}: No space left on "
                   f"device; {left.format(outdir=outdir)}\n")
    names = sorted(p.name for p in outdir.iterdir()) if outdir.exists() else None
    assert names == {0: [] if exists else None, 2: ["fig3_pulse.csv", "fig3_pulse.png"]}[room]


# -- statespace of a large model: each stage on stderr (issue 22, item 6) ----------------------
#: A stage's time as the lines print it (3 significant digits), s.
SECONDS = r"\d[\d.e+-]* s"


@pytest.mark.parametrize("dt, stages", [
    ([], ["linearising the 19-state model", "writing {path}",
          "the modes: the eigenvalues of a 19 x 19 matrix"]),
    (["--dt", "0.01"], ["linearising the 19-state model",
                        "the zero-order hold: the exponential of a 21 x 21 matrix",
                        "writing {path}", "the modes: the eigenvalues of a 19 x 19 matrix"])])
def test_a_large_statespace_model_reports_each_stage_as_it_starts(capsys, tmp_path,
                                                                  monkeypatch, dt, stages):
    path = tmp_path / "m.npz"
    status, quiet, err = run(capsys, "statespace", *dt, "--output", path)
    assert status == 0 and err == ""        # 19 states: below PROGRESS_STATES, no lines
    monkeypatch.setattr(statespace_command, "PROGRESS_STATES", 19)
    status, out, err = run(capsys, "statespace", *dt, "--output", path)
    assert status == 0 and out == quiet     # the same summary on stdout
    count = len(stages)
    expected = [re.escape(f"viscobeam statespace: [1/{count}] {stages[0]} ...")]
    expected += [re.escape(f"viscobeam statespace: [{k + 1}/{count}] "
                           f"{text.format(path=path)} ... ([{k}/{count}] took ") + SECONDS
                 + r"\)" for k, text in enumerate(stages[1:], start=1)]
    expected.append(re.escape(f"viscobeam statespace: done ([{count}/{count}] took ")
                    + SECONDS + r"\)")
    lines = err.splitlines()
    assert len(lines) == len(expected), err
    for line, pattern in zip(lines, expected):
        assert re.fullmatch(pattern, line), (line, pattern)


@pytest.mark.parametrize("drive, omega, dt", [("motor", 0.0, None), ("torque", 3.0, None),
                                              ("motor", 0.0, 0.01)])
def test_one_modal_analysis_gives_the_rigid_modes_and_the_summary(drive, omega, dt):
    from viscobeam_ros.model import statespace
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    model = statespace.linearize(ArmSystem(ArmParameters(), drive), omega=omega)
    if dt is not None:
        model = statespace.discretize(model, dt)
    rigid, modes = statespace.modal_analysis(model)
    assert rigid == statespace.rigid_body_modes(model) >= 1
    assert modes == statespace.modal_summary(model) and modes  # the same eigvals call: equal

"""Tests of ``viscobeam plot``, ``viscobeam export`` and ``viscobeam demo`` (:mod:`viscobeam_ros.
cli_runs`).

``plot`` and ``export`` run in-process on a bag written with
:class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` and on a CSV of ``viscobeam simulate``.
``demo`` runs in-process too (its launcher node gets a private rclpy context), starting the
simulator, the LQG controller and the recorder as subprocesses in the ``ros_domain`` fixture's
domain; its summary numbers are checked against the offline closed loop of the same controller
computed in the test (no ROS, no pacing: 1 rad on the soft arm settles in 1.28 s with 3.7 %
overshoot and a 61 mm peak): the timing-independent figures (rest at start, the final angle, the
saturated start) closely, the transient (which depends on the wall-clock controller's missed
periods) as a labelled regression snapshot; the recording by its stamps (every tick, none
missing).  Rates and real-time factors per wall-clock second are measured in bench/.
"""

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from viscobeam_ros.cli import main as cli
from viscobeam_ros.control.closed_loop import closed_loop, manoeuvre_metrics
from viscobeam_ros.control.controllers import make_controller
from viscobeam_ros.io.config import load_config
from viscobeam_ros.io.rosbag2.writer import BagWriter
from viscobeam_ros.io.runs import DEFAULT_TOPICS, read_run
from viscobeam_ros.io.topics import RECORDED_TYPES
from viscobeam_ros.model.system import ArmSystem

ROOT = Path(__file__).resolve().parents[2]
TS = get_typestore(Stores.ROS2_JAZZY)
NS = 1_000_000_000
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: Real-time factor of the demo run by the test.
RTF = 0.5


def run(capsys, *argv):
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    return struct.unpack(">II", data[16:24])


def small_bag(path, n=200):
    JointState = TS.types["sensor_msgs/msg/JointState"]
    Header = TS.types["std_msgs/msg/Header"]
    Time = TS.types["builtin_interfaces/msg/Time"]
    Float64 = TS.types["std_msgs/msg/Float64"]
    with BagWriter(path) as bag:
        ids = {t: bag.add_topic(f"/{t}", RECORDED_TYPES[t]) for t in DEFAULT_TOPICS}
        for k in range(n):
            t = k * 1_000_000
            msg = JointState(header=Header(stamp=Time(sec=0, nanosec=t), frame_id=""),
                             name=["hub_joint"], position=np.array([np.sin(k / 30)]),
                             velocity=np.array([np.cos(k / 30) / 30e-3]),
                             effort=np.array([0.0]))
            bag.write(ids["joint_states"], NS + t, bytes(TS.serialize_cdr(
                msg, "sensor_msgs/msg/JointState")))
            for topic, value in (("tip_deflection", 1e-3 * np.sin(k / 5)),
                                 ("motor/current", 0.1 * k), ("motor/voltage", 3.0)):
                bag.write(ids[topic], NS + t + 1000, bytes(TS.serialize_cdr(
                    Float64(data=value), "std_msgs/msg/Float64")))


def test_plot_of_a_bag_and_of_a_csv(capsys, tmp_path):
    bag = tmp_path / "run"
    small_bag(bag)
    status, out, err = run(capsys, "plot", bag)
    assert status == 0, err
    png = tmp_path / "run.png"
    assert f"wrote {png}" in out and "200 samples" in out
    width, height = png_size(png)
    assert width == 1000 and height > 1000  # five panels
    status, out, err = run(capsys, "plot", bag / "run_0.mcap", "--output", tmp_path / "m.png")
    assert status == 0, err
    png_size(tmp_path / "m.png")

    csv = tmp_path / "sim.csv"
    status, _, err = run(capsys, "simulate", "--voltage-square", "6,0.05", "--duration", "0.2",
                         "--output", csv)
    assert status == 0, err
    status, out, err = run(capsys, "plot", csv, "--output", tmp_path / "sim.png",
                           "--title", "square wave")
    assert status == 0, err
    assert "201 samples" in out
    png_size(tmp_path / "sim.png")


def test_export_writes_the_table_and_plot_reads_it(capsys, tmp_path):
    bag = tmp_path / "run"
    small_bag(bag, n=50)
    out_csv = tmp_path / "run.csv"
    status, out, err = run(capsys, "export", bag, "--output", out_csv)
    assert status == 0, err
    assert "50 rows" in out
    lines = out_csv.read_text().splitlines()
    assert lines[0] == "t,theta,omega,tip_deflection,voltage,current"
    assert len(lines) == 51
    table = read_run(out_csv)
    np.testing.assert_allclose(table["current"], 0.1 * np.arange(50))
    np.testing.assert_allclose(table["voltage"][1:], 3.0)  # the first: before any command
    status, _, err = run(capsys, "plot", out_csv)
    assert status == 0, err
    png_size(tmp_path / "run.png")


@pytest.mark.parametrize("argv, needle", [
    (["plot", "{tmp}/none"], "does not exist"),
    (["plot", "{tmp}/bag", "--output", "{tmp}/x.jpg"], "suffix"),
    (["export", "{tmp}/bag", "--output", "{tmp}/x.txt"], "suffix"),
    (["export", "{tmp}/bag"], "--output"),
    (["demo", "--outdir", "{tmp}/bag"], "exists already"),
    (["demo", "--outdir", "{tmp}/out", "--config", "{tmp}/none.yaml"], "none.yaml"),
    (["demo", "--outdir", "{tmp}/out", "--target", "0"], "--target"),
])
def test_usage_errors_are_one_line(capsys, tmp_path, argv, needle):
    small_bag(tmp_path / "bag", n=5)
    status, out, err = run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert status == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and ": error: " in lines[0] and needle in lines[0], err
    assert not (tmp_path / "out").exists()


def test_demo_records_plots_and_summarises_a_manoeuvre(capsys, tmp_path, ros_domain):
    outdir = tmp_path / "demo"
    # at half real time the Python controller keeps its 10 ms sample period even when other
    # work loads the machine (at full speed on a busy 2-core machine it can miss many)
    status, out, err = run(capsys, "demo", "--duration", "3", "--outdir", outdir,
                           "--domain-id", ros_domain, "--real-time-factor", RTF)
    assert status == 0, err + out
    bag = outdir / "bag"
    assert (bag / "metadata.yaml").is_file() and (bag / "bag_0.mcap").is_file()
    assert png_size(outdir / "demo.png")[0] == 1000
    assert {p.name for p in (outdir / "logs").iterdir()} == {
        "recorder.log", "simulator.log", "lqg_controller.log"}
    summary = json.loads((outdir / "summary.json").read_text())
    table = read_run(bag)
    assert summary["domain_id"] == ros_domain and summary["target"] == 1.0
    note = f"summary.json: {json.dumps(summary)}"

    # the independent check: the offline closed loop of the same controller and plant (no
    # ROS, no pacing).  Its final state and saturated start do not depend on timing: the arm
    # is held at rest at the start, comes to rest at the target (what is left of the
    # transient after 1.5 s of settling is a sub-mm tip residual, far below 2e-3 rad), and
    # the 1 rad step saturates the supply at once
    params = load_config(ROOT / "config" / "soft_arm.yaml")
    ideal = closed_loop(ArmSystem(params), make_controller("lqg", params), 1.0, 3.0, 1e-3)
    offline = manoeuvre_metrics(ideal.t, ideal.theta, ideal.tip_deflection, ideal.voltage,
                                1.0, 1.5)
    assert summary["initial_theta"] == pytest.approx(0.0, abs=1e-4), note
    assert summary["final_theta"] == pytest.approx(offline.final_theta, abs=2e-3), note
    assert summary["final_error"] < summary["band"], note
    assert summary["voltage_peak"] == pytest.approx(offline.voltage_peak), note
    # the transient depends on the wall-clock controller's missed 10 ms periods (logged at
    # its shutdown): a regression snapshot of the spread measured on a loaded 2-core
    # machine (settling 1.3-2.4 s, peak 62-123 mm vs the offline 1.28 s, 61 mm)
    assert summary["settling_time"] < 2 * offline.settling_time + 0.3, note
    assert 0.5 * offline.tip_peak < summary["tip_peak"] < 2.5 * offline.tip_peak, note
    assert summary["residual_rms"] < summary["tip_peak"] / 10, note  # calmed
    # the recording: every simulator tick, by stamp (rates per wall-clock second are
    # timing figures: bench/bench_node.py and bench/bench_soak.py measure them)
    joint_count = summary["topics"]["/joint_states"]["messages"]
    assert summary["lost"] == "", note  # the recorder counted nothing lost before the bag
    assert summary["gaps"] == 0, note
    assert table.t.size == joint_count
    np.testing.assert_array_equal(np.round(np.diff(table.t) / 1e-3), 1.0)
    topics = summary["topics"]
    assert topics["/lqg_controller/reference"]["messages"] == 1
    joint = topics["/joint_states"]["messages"]
    # (each topic is recorded from the moment its subscription matched: tens of ms apart)
    assert topics["/tip_deflection"]["messages"] >= 0.98 * joint, note
    assert topics["/motor/voltage"]["type"] == "std_msgs/msg/Float64"

    # stdout shows the same numbers and where the files are
    final = re.search(r"final angle:\s+(\S+) rad", out)
    assert final and float(final.group(1)) == pytest.approx(summary["final_theta"], abs=1e-5)
    residual = re.search(r"residual vibration:\s+RMS (\S+) mm", out)
    assert float(residual.group(1)) == pytest.approx(1e3 * summary["residual_rms"], rel=1e-3)
    assert re.search(r"achieved rate:\s+simulator \d+(\.\d)? Hz \(real-time factor ", out)
    assert str(bag) in out and str(outdir / "demo.png") in out

    assert table.has("reference") and table.has("voltage") and table.has("current")
    assert table["theta"][-1] == pytest.approx(summary["final_theta"])

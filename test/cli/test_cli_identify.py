"""``viscobeam identify``: a fit from simulate CSVs end to end in-process, its outputs (the
fitted config loads with --config, the report, the figure), and every refusal as one line
with nothing written.  The fit itself: test/identify/; docs/identification.md.
"""

import csv

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cli_helpers import assert_usage_error, run
from viscobeam_ros.cli import main as cli
from viscobeam_ros.io.config import find_config, load_config

LAB = find_config("lab_arm.yaml")
#: The "rig": the lab arm with E, I_H and R changed by 20, 26 and -15 %.
RIG = ["beam.youngs_modulus=8.4e10", "hub.inertia=0.022", "motor.resistance=1.02"]
KEYS = "beam.youngs_modulus,hub.inertia,motor.resistance"
#: Seconds of the runs: above the lab arm's 1.69 s minimum.
DURATION = "2.5"
PROPERTY = settings(max_examples=10, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def simulate(path, square, seed):
    sets = [a for item in RIG + [f"sensors.seed={seed}"] for a in ("--set", item)]
    status = cli.main(["simulate", "--config", str(LAB), *sets, "--voltage-square", square,
                       "--duration", DURATION, "--output", str(path)])
    assert status == 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("identify")
    simulate(folder / "rig.csv", "3,0.25", 1)
    simulate(folder / "other.csv", "2,0.13", 2)
    return folder


@pytest.fixture(scope="module")
def fitted(runs):
    out = runs / "fitted.yaml"
    report = runs / "report.md"
    status = cli.main(["identify", str(runs / "rig.csv"), "--config", str(LAB), "--fit", KEYS,
                       "--output", str(out), "--validate", str(runs / "other.csv"),
                       "--report", str(report)])
    return status, out, report


def test_identify_writes_a_config_that_loads_with_the_fitted_values(fitted):
    status, out, _ = fitted
    assert status == 0
    params = load_config(out)
    truth = dict(item.split("=") for item in RIG)
    for key, value in truth.items():
        section, name = key.split(".")
        # through the lab arm's sensors (a count of 1.5 mrad, 0.02 mm, 10 mA) a 2.5 s
        # square wave gives these keys to 1e-4 relative (their 95 % intervals: 2e-5);
        # 1e-3 is the tolerance of the claim
        fitted = getattr(getattr(params, section), name)
        assert fitted == pytest.approx(float(value), rel=1e-3)
    # everything else is the base config's
    base = load_config(LAB).to_flat()
    assert {k: v for k, v in params.to_flat().items() if k not in truth} == \
        {k: v for k, v in base.items() if k not in truth}


def test_identify_reports_the_table_correlation_fit_and_figure(fitted):
    _, _, report = fitted
    text = report.read_text()
    for needle in ("| quantity | unit | initial | fitted | std. error | 95% interval | change",
                   "## Correlation", "| theta |", "validation %", "![measured against fitted]"
                   "(report.png)"):
        assert needle in text
    assert report.with_suffix(".png").stat().st_size > 10000
    rows = [line for line in text.splitlines() if line.startswith("| theta |")]
    estimation, validation = (float(c) for c in rows[0].strip("|").split("|")[2:4])
    assert estimation > 95.0 and validation > 95.0


def _refused(capsys, tmp_path, run_path, *extra, needles=()):
    out = tmp_path / "never.yaml"
    status, stdout, err = run(capsys, "identify", run_path, "--config", LAB,
                              "--output", out, *extra)
    assert_usage_error(status, stdout, err, *needles)
    assert not out.exists()


@pytest.mark.parametrize("keys, needle", [
    ("beam.youngs_modulu", "did you mean beam.youngs_modulus"),
    ("model.stencil", "not a real-valued key"),
    ("hub.inertia,hub.inertia", "twice"),
    ("hub.inertia,,motor.resistance", "an empty key"),
])
def test_bad_keys_are_refused_in_one_line(capsys, tmp_path, runs, keys, needle):
    _refused(capsys, tmp_path, runs / "rig.csv", "--fit", keys, needles=("--fit", needle))


def _copy_rows(source, target, keep):
    with open(source, newline="") as fh:
        rows = list(csv.reader(fh))
    with open(target, "w", newline="") as fh:
        csv.writer(fh).writerows([rows[0]] + keep(rows[1:]))


@pytest.mark.parametrize("change, needle", [
    (lambda rows: rows[:500], "too short for the slowest fitted dynamics"),
    (lambda rows: rows[:100] + rows[200:], "100 samples missing"),
    (lambda rows: rows[:10] + [rows[11], rows[10]] + rows[12:], "stamps out of order"),
])
def test_runs_that_cannot_be_fitted_are_refused_in_one_line(
        capsys, tmp_path, runs, change, needle):
    bad = tmp_path / "bad.csv"
    _copy_rows(runs / "rig.csv", bad, change)
    _refused(capsys, tmp_path, bad, "--fit", "hub.inertia", needles=(needle,))


def test_a_run_without_the_command_or_a_channel_is_refused(capsys, tmp_path):
    t = np.arange(3000) * 1e-3
    no_command = tmp_path / "a.csv"
    no_command.write_text("t,theta\n" + "".join(f"{x:.6f},0\n" for x in t))
    _refused(capsys, tmp_path, no_command, "--fit", "hub.inertia",
             needles=("no voltage command",))
    no_channel = tmp_path / "b.csv"
    no_channel.write_text("t,voltage\n" + "".join(f"{x:.6f},1\n" for x in t))
    _refused(capsys, tmp_path, no_channel, "--fit", "hub.inertia",
             needles=("no measured channel",))
    _refused(capsys, tmp_path, tmp_path / "missing.mcap", "--fit", "hub.inertia",
             needles=("does not exist",))


def test_a_fit_that_fails_exits_1_and_writes_nothing(capsys, tmp_path, runs):
    out = tmp_path / "f.yaml"
    status, stdout, err = run(capsys, "identify", runs / "rig.csv", "--config", LAB,
                              "--set", "hub.inertia=0.01", "--fit", KEYS, "--output", out,
                              "--report", tmp_path / "r.md", "--max-evaluations", "2")
    assert status == 1 and stdout == "", err
    assert err.count("\n") == 1 and "did not converge in 2 evaluations" in err
    assert list(tmp_path.iterdir()) == []


def test_the_delay_of_a_simulate_csv_cannot_be_estimated(capsys, tmp_path, runs):
    _refused(capsys, tmp_path, runs / "rig.csv", "--fit", "hub.inertia", "--estimate-delay",
             needles=("the command delay can be estimated from a recording",))


@PROPERTY
@given(st.text(min_size=1, max_size=40))
def test_any_fit_text_is_a_result_or_one_line(capsys, tmp_path, runs, text):
    out = tmp_path / "p.yaml"
    status, stdout, err = run(capsys, "identify", runs / "rig.csv", "--config", LAB,
                              "--fit", text, "--output", out, "--max-evaluations", "2")
    assert "Traceback" not in err
    if status == 2:
        assert stdout == "" and err.count("\n") == 1, err
        assert not out.exists()
    else:                   # a real key: fitted (0), or not within 2 evaluations (1)
        assert status in (0, 1), err
        assert out.exists() == (status == 0)
        out.unlink(missing_ok=True)


@PROPERTY
@given(st.lists(st.integers(1, 2499), min_size=1, max_size=5, unique=True),
       st.sampled_from(["drop", "swap", "repeat"]))
def test_any_damage_to_the_stamps_is_named(capsys, tmp_path, runs, rows, how):
    bad = tmp_path / "damaged.csv"

    def damage(data):
        data = list(data)
        for k in sorted(rows, reverse=True):
            k = min(k, len(data) - 2)
            if how == "drop":
                del data[k]
            elif how == "swap":
                data[k], data[k + 1] = data[k + 1], data[k]
            else:
                data.insert(k, data[k])
        return data
    _copy_rows(runs / "rig.csv", bad, damage)
    out = tmp_path / "p.yaml"
    status, stdout, err = run(capsys, "identify", bad, "--config", LAB, "--fit", "hub.inertia",
                              "--output", out, "--max-evaluations", "2")
    assert_usage_error(status, stdout, err)
    assert any(w in err for w in ("missing in the stamps", "out of order")), err
    assert not out.exists()

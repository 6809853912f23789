"""``viscobeam reproduce``, ``validate`` and ``discrepancies`` run end to end (quick grids).

The reproduce run is made once for the module (every figure, ``--quick``, about 8 s) and its
files are checked: one PNG and one CSV per figure, and the numbers the issue names -- the
default integrator bounded over the whole Fig. 6 sweep, the explicit scheme diverging above
its stability limit and not below, the spin-up bounded with stiffening and growing without.
"""

from pathlib import Path

import numpy as np
import pytest

from cli_helpers import read_columns as read_csv, run

from viscobeam_ros.cli import main as cli
from viscobeam_ros.cli.reproduce import selected_figures
from viscobeam_ros.paper.common import FIGURE_FILES, SPINUP_RATES
from viscobeam_ros.paper.discrepancies import DISCREPANCIES
from viscobeam_ros.paper.figures import FIGURES, explicit_step_for_eta

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    outdir = tmp_path_factory.mktemp("figures") / "new"      # created by the command
    status = cli.main(["reproduce", "--quick", "--outdir", str(outdir)])
    return status, outdir


@pytest.mark.slow
def test_every_figure_has_a_png_and_a_csv(reproduced):
    status, outdir = reproduced
    assert status == 0
    pngs = sorted(outdir.glob("*.png"))
    csvs = sorted(outdir.glob("*.csv"))
    assert len(pngs) == len(csvs) == len(FIGURES)
    assert {p.stem for p in pngs} == set(FIGURE_FILES.values())
    for png in pngs:
        data = png.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, png
        assert (outdir / f"{png.stem}.csv").exists()
    for path in csvs:
        columns = read_csv(path)
        assert len(columns) >= 2 and all("[" in name for name in columns), path
        assert len(next(iter(columns.values()))) > 3


def test_output_lists_the_files(capsys, tmp_path):
    status, out, err = run(capsys, "reproduce", "--quick", "--figure", "3", "--figure", "7",
                           "--outdir", tmp_path)
    assert status == 0, err
    assert f"{tmp_path / 'fig3_pulse.png'}" in out and f"{tmp_path / 'fig7_motor.csv'}" in out
    assert "ZOH vs closed form" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fig3_pulse.csv", "fig3_pulse.png", "fig7_motor.csv", "fig7_motor.png"]


@pytest.mark.slow
def test_fig6_numbers(reproduced):
    _, outdir = reproduced
    c = read_csv(outdir / "fig6_damping.csv")
    eta = c["eta [Pa s]"]
    mid = c["peak_tip_midpoint_dt0.001 [m]"]
    # default integrator: finite and physical (< 2e-4 m, twice the quasi-static 8.9e-5 m)
    assert np.all(np.isfinite(c["tip_2s_midpoint_dt0.001 [m]"])) and np.all(mid < 2e-4)
    _, limit = explicit_step_for_eta(35.0)
    diverged = np.isfinite(c["explicit_diverged_at [s]"])
    assert np.array_equal(diverged, eta > limit)
    assert np.all(np.isfinite(c["tip_2s_explicit [m]"][eta < limit]))


@pytest.mark.slow
def test_spinup_numbers(reproduced):
    _, outdir = reproduced
    c = read_csv(outdir / "spinup_kane.csv")
    t = c["t [s]"]
    for om in SPINUP_RATES:
        stiff = c[f"tip_stiffened_Omega{om:g} [m]"]
        soft = c[f"tip_unstiffened_Omega{om:g} [m]"]
        ref = c[f"tip_modal_reference_Omega{om:g} [m]"]
        # bounded: below 1 m on a 10 m beam, and back near zero after the spin-up
        assert np.abs(stiff).max() < 1.0
        assert np.abs(stiff[t > 16]).max() < 0.05
        # n = 8 peaks are O(h^2) = up to 4 % above the assumed-modes reference
        assert np.abs(stiff).max() == pytest.approx(np.abs(ref).max(), rel=0.05)
        # without stiffening: grows past every bound once Omega_s > omega_1 = 3.8 rad/s
        late = np.abs(soft[t > 19])
        assert np.nanmin(late) > 100.0 * np.abs(stiff).max()


@pytest.mark.slow
def test_coupled_and_motor_numbers(reproduced):
    _, outdir = reproduced
    c = read_csv(outdir / "coupled_motor_beam.csv")
    assert np.all(c["tip_deflection_paper_eq44 [mm]"] == 0)
    assert np.abs(c["tip_deflection_consistent [mm]"]).max() > 0.1
    m = read_csv(outdir / "fig7_motor.csv")
    np.testing.assert_allclose(m["omega [rad/s]"], m["omega_closed_form [rad/s]"],
                               atol=1e-8)


def test_outdir_that_is_a_file_is_a_usage_error(capsys, tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    status, out, err = run(capsys, "reproduce", "--quick", "--outdir", target)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and "error: argument --outdir" in err


def test_unknown_figure_is_a_usage_error(capsys):
    status, out, err = run(capsys, "reproduce", "--figure", "8")
    assert status == 2 and out == "" and "--figure" in err and err.count("\n") == 1


def test_figure_selection_order():
    assert selected_figures(None) == list(FIGURES)
    assert selected_figures(["7", "3", "7"]) == ["3", "7"]
    assert selected_figures(["5", "all"]) == list(FIGURES)


def test_validate_prints_and_writes_markdown(capsys, tmp_path):
    md = tmp_path / "validation.md"
    status, out, err = run(capsys, "validate", "--quick", "--case", "rotating", "--case",
                           "motor", "--markdown", md)
    assert status == 0, err
    assert "rows within tolerance" in out and "FAIL" not in out
    text = md.read_text()
    assert "| rotating |" in text and "| motor |" in text and "Why these tolerances" in text
    status, out, err = run(capsys, "validate", "--markdown", tmp_path / "no" / "v.md")
    assert status == 2 and "--markdown" in err


def test_discrepancies_prints_every_item(capsys):
    status, out, err = run(capsys, "discrepancies", "--quick")
    assert status == 0, err
    for item in DISCREPANCIES:
        assert f"\n{item}\n" in f"\n{out}", item
    assert out.count("measured:") == len(DISCREPANCIES)


def test_published_figures_are_small_and_complete():
    # docs/figures is made by: viscobeam reproduce --figure all --outdir docs/figures
    figures = Path(__file__).resolve().parents[2] / "docs" / "figures"
    assert set(FIGURE_FILES) == set(FIGURES)
    files = [figures / f"{stem}{suffix}" for stem in FIGURE_FILES.values()
             for suffix in (".png", ".csv")]
    assert all(f.exists() for f in files), [f.name for f in files if not f.exists()]
    assert sum(f.stat().st_size for f in files) < 3 * 1024 ** 2

"""Benchmark (accuracy target of issue 24): the frequency response of a 60 s chirp through the
lab arm's sensors against the model.

A 4.5 V linear chirp from 0.5 to 20 Hz drives ``config/lab_arm.yaml`` (quantised encoder and
its differenced rate, noisy and filtered strain gauge, noisy current, one tick of delay) in
``viscobeam simulate`` (the lock-step graph gives the same run: test/ros/test_exciter_node.py)
for several noise seeds, recorded with 10 s at rest after it (the exciter's ``rest``);
``viscobeam_ros.control.frf`` estimates the response
in the chirp's band from the sensor columns and the modes from its peaks, compared with the
model's first two flexible modes (its state space at rest).  The same seeds' 60 s of chirp
alone, in the default band, are the comparison.  Targets: frequencies within 1 %, damping
ratios within 15 %, the tip's coherence above 0.95 across the band.  Run::

    python bench/bench_frf.py [--quick]

or ``bench/run_all.py --only frf`` (writes its section of docs/benchmarks.md).
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402  (bench/ helper, found through sys.path)
from common import fmt, table  # noqa: E402

from viscobeam_ros.cli import main as cli  # noqa: E402
from viscobeam_ros.cli.inputs import MEASURED  # noqa: E402
from viscobeam_ros.control import frf  # noqa: E402
from viscobeam_ros.io.config import load_config  # noqa: E402
from viscobeam_ros.io.tables import read_table  # noqa: E402
from viscobeam_ros.model.system import ArmSystem  # noqa: E402
from viscobeam_ros.sim.signals import Chirp  # noqa: E402

LAB_ARM = common.REPO_ROOT / "config" / "lab_arm.yaml"
#: The chirp (V, Hz, Hz), its length (s) and the noise seeds of the sensors.
AMPLITUDE, F_START, F_END = 4.5, 0.5, 20.0
DURATION = 60.0
#: Rest recorded after the chirp, s (0 V): the sweep's last seconds then lie inside the
#: last Welch segment rather than under its tapered end.
REST = 10.0
DT = 1e-3
SEEDS = (0, 1, 2, 3, 4)
QUICK = {"SEEDS": (0,)}
#: Targets: relative error of the frequencies and damping ratios, least coherence (tip).
FREQUENCY_TARGET, DAMPING_TARGET, COHERENCE_TARGET = 0.01, 0.15, 0.95
MODES = 2


def _command_file(directory: Path) -> Path:
    """The chirp then :data:`REST` s at 0 V, on the step grid, for ``--voltage-csv``."""
    t = np.arange(int(round((DURATION + REST) / DT)) + 1) * DT
    volts = Chirp(AMPLITUDE, F_START, F_END, DURATION).waveform(t)
    volts[t >= DURATION] = 0.0
    path = directory / "chirp_and_rest.csv"
    np.savetxt(path, np.column_stack([t, volts]), delimiter=",", header="t,voltage",
               comments="")
    return path


def _simulate(seed: int, path: Path, drive: list[str], duration: float) -> dict:
    """``viscobeam simulate`` of the lab arm with sensor seed ``seed``: its columns."""
    with contextlib.redirect_stdout(io.StringIO()):  # its summary: not the bench's output
        status = cli.main(["simulate", "--config", str(LAB_ARM), "--set",
                           f"sensors.seed={seed}", *drive, "--duration", str(duration),
                           "--output", str(path)])
    if status != 0:
        raise RuntimeError(f"viscobeam simulate exited with {status}")
    header, data = read_table(path)
    return {name: data[:, k] for k, name in enumerate(header)}


def measure(seed: int, directory: Path, command: Path) -> dict:
    """The chirp and rest with sensor seed ``seed`` (the modes, their errors and the
    coherence in the chirp's band), and the chirp alone (its coherence in the default
    band)."""
    col = _simulate(seed, directory / f"rest_{seed}.csv", ["--voltage-csv", str(command)],
                    DURATION + REST)
    alone = _simulate(seed, directory / f"chirp_{seed}.csv",
                      ["--voltage-chirp", f"{AMPLITUDE},{F_START},{F_END}"], DURATION)
    channels = {name: col[column] for name, column in MEASURED.items()}
    dt = float(col["t"][1] - col["t"][0])
    band = (F_START, F_END)
    estimate = frf.h1_estimate(col["voltage"], channels, dt, band=band)
    fine = frf.full_record_response(col["voltage"], channels, dt, band)
    modes = frf.modes_from_peaks(estimate, fine, MODES)
    default = frf.h1_estimate(alone["voltage"], {frf.MODE_CHANNEL: alone["measured_tip"]},
                              dt)
    reference = frf.model_modes(ArmSystem(load_config(LAB_ARM), "motor"))[:MODES]
    coherence = estimate.coherence[frf.MODE_CHANNEL]
    return {"seed": seed, "modes": modes, "reference": reference,
            "band": (float(estimate.frequency[0]), float(estimate.frequency[-1])),
            "coherence": float(np.min(coherence)), "segment": estimate.segment,
            "alone": float(np.min(default.coherence[frf.MODE_CHANNEL])),
            "alone_band": (float(default.frequency[0]), float(default.frequency[-1])),
            "alone_in_band": _least_in_band(alone, dt, band),
            "averages": estimate.averages,
            "other_coherence": {name: float(np.min(c)) for name, c in
                                estimate.coherence.items() if name != frf.MODE_CHANNEL}}


def _least_in_band(col: dict, dt: float, band: tuple[float, float]) -> float:
    """The tip's least coherence of the chirp alone over the whole ``band``."""
    est = frf.h1_estimate(col["voltage"], {frf.MODE_CHANNEL: col["measured_tip"]}, dt,
                          band=band)
    return float(np.min(est.coherence[frf.MODE_CHANNEL]))


def report(results: list[dict]) -> str:
    reference = results[0]["reference"]
    rows, worst_f, worst_z = [], 0.0, 0.0
    for r in results:
        for k, mode in enumerate(r["modes"]):
            ref = reference[k]
            ef = mode.frequency_hz / ref.frequency_hz - 1
            ez = mode.damping_ratio / ref.damping_ratio - 1
            worst_f, worst_z = max(worst_f, abs(ef)), max(worst_z, abs(ez))
            rows.append([str(r["seed"]), str(k + 1), fmt(mode.frequency_hz),
                         f"{100 * ef:+.3f} %", fmt(mode.damping_ratio), f"{100 * ez:+.1f} %",
                         f"{r['coherence']:.4f}" if k == 0 else "",
                         f"{r['alone']:.4f} / {r['alone_in_band']:.4f}" if k == 0 else ""])
    found = all(len(r["modes"]) == MODES for r in results)
    least = min(r["coherence"] for r in results)
    band = results[0]["band"]
    alone_band = results[0]["alone_band"]
    alone = min(r["alone"] for r in results)
    alone_in_band = min(r["alone_in_band"] for r in results)
    others = ", ".join(f"{name} {fmt(min(r['other_coherence'][name] for r in results))}"
                       for name in results[0]["other_coherence"])
    met = (found and worst_f <= FREQUENCY_TARGET and worst_z <= DAMPING_TARGET
           and least > COHERENCE_TARGET)
    lines = [
        "## FRF of a chirp through the lab arm's sensors (`bench/bench_frf.py`)",
        "",
        f"A {fmt(AMPLITUDE)} V linear chirp, {fmt(F_START)} to {fmt(F_END)} Hz over "
        f"{fmt(DURATION)} s, then {fmt(REST)} s at 0 V, through `config/lab_arm.yaml` "
        f"(`viscobeam simulate`, its sensor columns; seeds "
        f"{', '.join(str(r['seed']) for r in results)} of the sensor noise). "
        f"H1 in the chirp's band (`--band {fmt(F_START)},{fmt(F_END)}`): "
        f"{results[0]['averages']} Welch segments of {fmt(results[0]['segment'])} s; "
        f"modes: a one-mode rational fit of the full record around each peak of the tip's "
        f"response (`viscobeam_ros/control/frf.py`). Model: "
        + "; ".join(f"{fmt(m.frequency_hz)} Hz, zeta {fmt(m.damping_ratio)}"
                    for m in reference) + ".",
        "",
        table(["seed", "mode", "f (Hz)", "vs model", "zeta", "vs model",
               "tip coherence (min)", "chirp alone: default band / chirp's band"], rows),
        "",
        f"Worst over the seeds: frequency {100 * worst_f:.3f} % (target 1 %), damping "
        f"{100 * worst_z:.1f} % (target 15 %), tip coherence {least:.4f} (target > 0.95) "
        f"over {fmt(band[0])}-{fmt(band[1])} Hz; the other channels' least coherence: "
        f"{others} (the encoder's quantised angle and rate are noise where the hub barely "
        f"moves, above 10 Hz). Target {'**met**' if met else '**missed**'}.",
        "",
        f"The chirp alone ({fmt(DURATION)} s recorded): the tip's coherence is at least "
        f"{alone:.4f} over the default band, {fmt(alone_band[0])}-{fmt(alone_band[1])} Hz "
        f"(where the Welch input spectrum is within 13 dB of its peak), but {alone_in_band:.4f} "
        f"over {fmt(F_START)}-{fmt(F_END)} Hz: the sweep's last seconds lie under the tapered "
        f"end of the last Hann segment, where the input counts for little against the noise "
        f"of the other segments. Recording the rest after the excitation puts them inside "
        f"it.",
    ]
    return "\n".join(lines) + "\n"


def run(quick: bool) -> str:
    seeds = QUICK["SEEDS"] if quick else SEEDS
    with tempfile.TemporaryDirectory() as tmp:
        command = _command_file(Path(tmp))
        results = [measure(seed, Path(tmp), command) for seed in seeds]
    return report(results)


def main(argv: list[str] | None = None) -> int:
    return common.script_main(run, __doc__, "one seed only", argv)


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the cost per step of the model extensions against the base model, same run.

Three models -- the base arm, the arm with a tip payload and a flexible joint, and the arm
with every extension on (payload with rotary inertia, flexible damped joint, Coulomb and
viscous friction with stiction) -- stepped by each integrator at the sizes where it is used
(exponential for small n; midpoint dense up to n = 64, banded above) at dt = 1 ms, motor
drive, a +-12 V square wave (the hub reverses, so the friction passes through its stop and
stick steps).
Repeats are interleaved round-robin over all configurations and the median is reported; the
ratios are against the base model of the same run.  Only the public API is used::

    python bench/bench_extensions.py [--quick]

or ``bench/run_all.py --only extensions`` (writes its section of docs/benchmarks.md).
"""

from __future__ import annotations

import gc
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402  (bench/ helper, found through sys.path)
from common import fmt, table  # noqa: E402

from viscobeam_ros.model.parameters import ArmParameters  # noqa: E402
from viscobeam_ros.model.system import ArmSystem  # noqa: E402
from viscobeam_ros.sim.integrators import make_stepper  # noqa: E402
from viscobeam_ros.sim.signals import VoltageSquare  # noqa: E402

#: The models compared (dotted overrides of the Table 1 arm).
PAYLOAD_JOINT = {"payload.mass": 0.5, "joint.flexible": True, "joint.stiffness": 500.0}
EVERYTHING = {**PAYLOAD_JOINT, "payload.inertia": 0.01, "joint.damping": 0.5,
              "friction.coulomb": 0.05, "friction.viscous": 0.01, "friction.stiction": 0.08}
MODELS = {"base": {}, "payload + joint": PAYLOAD_JOINT, "everything on": EVERYTHING}
#: ``(integrator, segments)`` configurations, step (s), simulated seconds per timed repeat,
#: repeats.
CONFIGS = (("exponential", 8), ("exponential", 32), ("midpoint", 8), ("midpoint", 64),
           ("midpoint", 256))
DT = 1e-3
SECONDS = 2.0
REPEATS = 7
#: Input: +-12 V, reversing every second.
SIGNAL = VoltageSquare(12.0, 1.0)
#: ``--quick``: a smoke run of the same code paths (numbers not representative).
QUICK = {"CONFIGS": (("exponential", 8), ("midpoint", 8), ("midpoint", 128)),
         "SECONDS": 0.2, "REPEATS": 2}


@dataclass
class Result:
    model: str
    integrator: str
    n: int
    times: list = field(default_factory=list)
    setup: list = field(default_factory=list)
    solver: str = ""
    iterations: float = 0.0
    residual: float = 0.0

    def step_us(self, steps: int) -> float:
        """Median wall time of one step, microseconds."""
        return 1e6 * common.median(self.times) / steps


def _log(message: str) -> None:
    print(f"[bench_extensions] {message}", file=sys.stderr, flush=True)


def measure(configs, seconds: float, repeats: int) -> tuple[list[Result], int]:
    steps = int(round(seconds / DT))
    inputs = [np.asarray(SIGNAL(k * DT), dtype=float) for k in range(steps)]
    runs = []
    for integrator, n in configs:
        for name, values in MODELS.items():
            system = ArmSystem(ArmParameters().with_values({**values, "beam.segments": n}),
                               "motor")
            runs.append((system, Result(name, integrator, n)))
    for rep in range(repeats):
        for system, res in runs:
            elapsed, stepper = common.timed(lambda: make_stepper(system, DT, res.integrator))
            res.setup.append(elapsed)
            res.solver = stepper.solver

            def loop(stepper=stepper, x=system.rest_state()):
                advance = stepper.advance
                for u in inputs:
                    x = advance(x, u)
                return x

            gc.disable()
            try:
                elapsed, x_end = common.timed(loop)
            finally:
                gc.enable()
            if not np.all(np.isfinite(x_end)):
                raise RuntimeError(f"{res.model}, n = {res.n}: the run ended non-finite")
            res.times.append(elapsed)
            res.iterations = stepper.stats.iterations / stepper.stats.steps
        _log(f"repeat {rep + 1}/{repeats} done")
    for system, res in runs:           # untimed: the same run with the energy ledger
        stepper = make_stepper(system, DT, res.integrator)
        flows = stepper.enable_energy_ledger()
        x = system.rest_state()
        for u in inputs:
            x = stepper.advance(x, u)
        change = system.energy(x) - system.energy(system.rest_state())
        res.residual = abs(change - flows.input_work + flows.dissipated) / flows.input_work
    return [res for _, res in runs], steps


def report(results: list[Result], steps: int, seconds: float, repeats: int) -> str:
    base = {(r.integrator, r.n): r for r in results if r.model == "base"}
    rows = []
    ratios = {}
    for r in results:
        step = r.step_us(steps)
        ratio = step / base[r.integrator, r.n].step_us(steps)
        ratios[r.integrator, r.n, r.model] = ratio
        rows.append((r.n, f"{r.integrator} ({r.solver})", r.model, fmt(step), f"{ratio:.2f}",
                     fmt(DT / (1e-6 * step)), f"{1e3 * common.median(r.setup):.1f}",
                     f"{r.iterations:.2f}", f"{r.residual:.1e}"))
    header = ("n", "integrator", "model", "µs / step (median)", "× base", "real-time factor",
              "stepper setup [ms]", "iterations / step", "power-balance residual")
    worst = max(v for (_, _, model), v in ratios.items() if model == "everything on")
    lines = [
        "## Model extensions: cost per step (`bench/bench_extensions.py`)", "",
        "The base arm against the arm with a 0.5 kg payload and a 500 N m/rad flexible joint "
        "(*payload + joint*) and with every extension on (*everything on*: also 0.01 kg m² "
        "rotary payload inertia, 0.5 N m s/rad joint damping, Coulomb 0.05 N m, stiction "
        "0.08 N m, viscous 0.01 N m s/rad), motor drive, ±12 V reversing every second, "
        f"dt = {DT * 1e3:g} ms; {seconds:g} s simulated per repeat, {repeats} repeats "
        "interleaved over all configurations, median. Measured on a **shared** machine "
        "(other engineers' jobs on the same 2 cores): the ratios within one run are what "
        "counts. The residual |E − E₀ − W_in + D| / W_in is that of the same run with the "
        "energy ledger (untimed).", "",
        table(header, rows, "rllrrrrrr"), "",
        f"With everything on a step costs at most **{worst:.2f}×** the base model's of the "
        "same integrator and n. The joint adds two states (a 2 × 2 solve after the beam in "
        "the midpoint map; two rows of the exponential's dense matrices); the set-valued "
        "friction adds, per step, the evaluation that decides stick, stop or slide (the held "
        "map when the output is at rest) and the tables of the held map at setup.",
    ]
    return "\n".join(lines) + "\n"


def run(quick: bool) -> str:
    settings = {"CONFIGS": CONFIGS, "SECONDS": SECONDS, "REPEATS": REPEATS}
    if quick:
        settings.update(QUICK)
    results, steps = measure(settings["CONFIGS"], settings["SECONDS"], settings["REPEATS"])
    return report(results, steps, settings["SECONDS"], settings["REPEATS"])


def main(argv: list[str] | None = None) -> int:
    return common.script_main(run, __doc__, argv=argv)


if __name__ == "__main__":
    sys.exit(main())

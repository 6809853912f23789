"""The Monte Carlo example of docs/studies.md: measured, its table and figure regenerated
(``./dev docs mc-study``; 1,000 runs take minutes).

LQG designed on the nominal soft arm (config/soft_arm.yaml) carrying a 50 g tip payload (the
study's nominal: a sensor and its mount at the tip of the strip), a 1 rad rest-to-rest
manoeuvre recorded for 6 s, 1,000 Latin-hypercube samples with +-20 % uniform uncertainty on
the beam stiffness (Young's modulus), the payload and the motor constant, and the pass rate
against ``settling_time<=2.5`` and ``tip_rms<=5e-5`` (residual window t >= 3 s).  An
uncertain key the model does not have, or whose nominal is zero, is left out and the table
says so.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from ..cli import main as cli
from ..io.config import find_config, load_config
from ..io.markdown import fmt, table
from ..model.parameters import parameter_specs
from ..sweep.output import parse_spec_line, read_results

#: Keys with +-UNCERTAINTY around the nominal soft arm (those the model has are used).
UNCERTAIN = ("beam.youngs_modulus", "payload.mass", "motor.torque_constant")
#: Relative half-width of the uniform uncertainty.
UNCERTAINTY = 0.2
#: Pass conditions (docs/studies.md): settled within 2.5 s, residual RMS at most 0.05 mm
#: (the nominal arm with its payload: 1.80 s and 0.0206 mm).
SPECS = ("settling_time<=2.5", "tip_rms<=5e-5")
#: The manoeuvre of docs/control.md, recorded longer: the 50 g payload slows the settling
#: to 1.8 s, so the residual window starts at 3 s.
MANOEUVRE = ["--controller", "lqg", "--target", "1", "--duration", "6", "--residual-from", "3"]
SEED = 1
#: The nominal model, as the docs name it, and what the study sets on top of it: a 50 g tip
#: payload (23 % of the strip's 0.173 kg, so that its uncertainty matters).
CONFIG_NAME = "config/soft_arm.yaml"
NOMINAL = ("payload.mass=0.05",)
#: Samples of the study in docs/studies.md.
RUNS = 1000


def varies(nominal: dict) -> tuple[list[str], list[str]]:
    """``--vary`` arguments for the uncertain keys the model has, and the keys it lacks."""
    args, missing = [], []
    for key in UNCERTAIN:
        value = nominal.get(key)
        if key not in parameter_specs() or not value:
            missing.append(key)
            continue
        low, high = (1 - UNCERTAINTY) * value, (1 + UNCERTAINTY) * value
        args += ["--vary", f"{key}=uniform({low!r},{high!r})"]
    return args, missing


def measure(figure: Path, revision: str, runs: int = RUNS) -> str:
    """Run the study, draw its histograms to ``figure`` and return the Markdown section
    (``revision``: the git revision the text names)."""
    config = find_config("soft_arm.yaml")
    nominal = load_config(config, NOMINAL).to_flat()
    vary, missing = varies(nominal)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "mc.parquet"
        argv = ["sweep", "--config", str(config), *sum((["--set", s] for s in NOMINAL), []),
                *MANOEUVRE, *vary, "--samples", str(runs),
                "--lhs", "--seed", str(SEED), *sum((["--spec", s] for s in SPECS), []),
                "--output", str(out), "--plot", str(figure)]
        start = time.perf_counter()
        status = cli.main(argv)
        wall = time.perf_counter() - start
        if status != 0:
            raise RuntimeError(f"mc-study: viscobeam sweep exited with {status}")
        _, rows = read_results(out)
    shown = [CONFIG_NAME if a == str(config) else a for a in argv[:-4]]
    command = "viscobeam " + " ".join(a if "(" not in a else f"'{a}'" for a in shown)
    ok = sum(r["passed"] for r in rows)
    failed = sum(1 for r in rows if r["error"])
    uncertain = [(key, f"{nominal[key]:g}", f"uniform ±{100 * UNCERTAINTY:g} %")
                 for key in UNCERTAIN if key not in missing]
    stats = []
    for metric, unit, scale in (("settling_time", "s", 1.0), ("tip_rms", "mm", 1e3),
                                ("peak_tip", "mm", 1e3), ("theta_error", "mrad", 1e3),
                                ("peak_voltage", "V", 1.0)):
        v = scale * np.array([r[metric] for r in rows], dtype=float)
        finite = v[np.isfinite(v)]
        q = np.percentile(finite, [5, 50, 95]) if finite.size else [np.nan] * 3
        stats.append((f"{metric} [{unit}]", *(fmt(x) for x in q),
                      f"{v.size - finite.size}"))
    per_spec = []
    for text in SPECS:
        line = parse_spec_line(text)
        meets = sum(line.passes(float(r[line.metric])) for r in rows)
        per_spec.append((f"`{text}`", f"{meets} of {len(rows)} "
                                      f"({100 * meets / len(rows):.1f} %)"))
    lines = [
        f"Measured {time.strftime('%Y-%m-%d')} by `./dev docs mc-study` on a 2-core "
        f"machine shared with other work ({len(rows)} runs in {wall:.0f} s with the default "
        f"workers; git {revision}).", "",
        "```", command, "```", "",
        table(("uncertain key", "nominal", "distribution"), uncertain, align="lll"), "",
    ]
    if missing:
        lines += [f"Not in this model yet, or zero in the nominal arm (left out of this "
                  f"measurement; rerun `./dev docs mc-study` once they exist): "
                  f"{', '.join(f'`{k}`' for k in missing)}.", ""]
    lines += [
        f"**Pass rate: {ok} of {len(rows)} runs ({100 * ok / len(rows):.1f} %)** meet "
        f"{' and '.join(f'`{s}`' for s in SPECS)} ({failed} runs failed).", "",
        table(("spec line", "runs meeting it"), per_spec, align="lr"), "",
        table(("metric", "5 %", "median", "95 %", "not finite"), stats), "",
        f"![Monte Carlo histograms](figures/{figure.name})",
    ]
    return "\n".join(lines)

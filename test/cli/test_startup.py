"""What a ``viscobeam`` command line imports (issue 22): only what the named command uses.

Guarded by the modules a fresh interpreter has loaded, not by time (the times are in
bench/bench_startup.py and docs/benchmarks.md).
"""

import json
import subprocess
import sys

import pytest

from viscobeam_ros.cli import main as cli

#: Libraries that no command line which names no subcommand may import.
SUBCOMMAND_LIBRARIES = ("numpy", "scipy", "numba", "matplotlib", "rclpy", "dask", "pyarrow",
                        "ruamel", "tqdm", "rosbags", "mcap")
#: Libraries of other subcommands (figures, sweeps, bags, ROS) that a ``simulate`` or a
#: ``control`` without ``--plot`` never needs.
NOT_FOR_A_RUN = ("matplotlib", "scipy.stats", "rclpy", "dask", "pyarrow", "rosbags", "mcap")

#: Runs ``cli.main.main(argv)`` in a fresh interpreter and prints its status and which of
#: the given modules it loaded.
_PROBE = r"""
import contextlib, io, json, sys
from viscobeam_ros.cli.main import main
argv, modules = json.loads(sys.argv[1]), json.loads(sys.argv[2])
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    status = main(argv)
print(json.dumps({"status": status, "loaded": [m for m in modules if m in sys.modules]}))
"""


def loaded_after(argv, modules):
    """``(exit status, the modules of ``modules`` in sys.modules)`` after ``main(argv)``."""
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argv), json.dumps(modules)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.splitlines()[-1])
    return result["status"], result["loaded"]


@pytest.mark.parametrize("argv, status", [(["--help"], 0), (["--version"], 0),
                                          ([], 2), (["simulat"], 2)])
def test_a_line_naming_no_command_imports_no_subcommand_library(argv, status):
    assert loaded_after(argv, list(SUBCOMMAND_LIBRARIES)) == (status, [])


@pytest.mark.slow  # a run in a fresh interpreter: a second or two
@pytest.mark.parametrize("argv, absent", [
    (["simulate", "--duration", "0.01", "--torque-pulse", "1,0.005"], NOT_FOR_A_RUN),
    (["control", "--controller", "lqg", "--target", "0.5", "--duration", "0.01"],
     NOT_FOR_A_RUN),
    # an in-process grid sweep to CSV: no Dask, no Arrow, no figure (its definitions load
    # scipy.stats for the Monte Carlo distributions)
    (["sweep", "--vary", "beam.viscosity=1e5,2e5", "--torque-pulse", "1,0.005", "--duration",
      "0.01", "--workers", "0", "--output", "{dir}/sweep.csv"],
     ("matplotlib", "rclpy", "dask", "distributed", "pyarrow", "rosbags", "mcap"))])
def test_a_run_imports_only_what_it_uses(argv, absent, tmp_path):
    argv = [word.format(dir=tmp_path) for word in argv]
    status, loaded = loaded_after(argv, list(absent) + ["numba"])
    assert status == 0
    assert loaded == ["numba"]          # the compiled core: the probe sees what it reports


def test_every_entry_of_the_table_loads_its_command():
    for entry in cli.COMMANDS:
        command = cli.load_command(entry)
        assert command.name == entry.name and entry.help and command.description


#: After ``viscobeam warm-up``, the default runs of every command that steps the compiled
#: core (and the simulator node's step, built as the node builds it) and prints the kernel
#: signatures they added: none, if the warm-up compiled them all.
_AFTER_WARM_UP = r"""
import contextlib, io, json, sys
from viscobeam_ros.cli.main import main
from viscobeam_ros.io import float_text
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim import block, kernels
from viscobeam_ros.sim.simulator import Simulator

def signatures():
    return {f"{module.__name__}.{name}:{signature}"
            for module in (kernels, block, float_text) for name, item in vars(module).items()
            if hasattr(item, "py_func") for signature in item.signatures}

out = sys.argv[1]
with contextlib.redirect_stdout(io.StringIO()):
    assert main(["warm-up"]) == 0
    warm = signatures()
    for line in json.loads(sys.argv[2]):
        assert main([word.format(dir=out) for word in line]) == 0, line
Simulator(ArmSystem(ArmParameters(), "motor"), 1e-3).warm_up()
print(json.dumps(sorted(signatures() - warm)))
"""

#: Default runs a user starts first (``{dir}``: a temporary directory).
DEFAULT_RUNS = (
    ["simulate", "--torque-pulse", "0.55,2", "--duration", "0.003", "--output",
     "{dir}/a.csv"],
    ["simulate", "--voltage-square", "5,2.5", "--duration", "0.003"],
    ["simulate", "--hub-angle-profile", "spinup:6,15", "--duration", "0.003"],
    ["control", "--controller", "pd", "--target", "1", "--duration", "0.003"],
    ["control", "--controller", "lqg", "--target", "1", "--duration", "0.003", "--output",
     "{dir}/c.csv"],
    ["sweep", "--vary", "beam.viscosity=1e5,3e5,9e5", "--voltage-square", "5,2.5",
     "--duration", "0.003", "--workers", "0", "--output", "{dir}/s.csv"],
)


@pytest.mark.slow  # seven runs in a fresh interpreter (a minute of compiling on an empty cache)
def test_warm_up_compiles_every_kernel_of_the_default_runs(tmp_path):
    out = subprocess.run([sys.executable, "-c", _AFTER_WARM_UP, str(tmp_path),
                          json.dumps(DEFAULT_RUNS)], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.splitlines()[-1]) == []


def test_warm_up_reports_a_failing_line_by_its_status(monkeypatch, capsys):
    monkeypatch.setattr(cli, "WARM_UP_LINES", (("simulate", "--duration", "0"),))
    assert cli.main(["warm-up"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("viscobeam simulate: error:") and len(err.splitlines()) == 1, err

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
#: Libraries of other subcommands (figures, sweeps, bags, ROS) that ``simulate`` never needs.
NOT_FOR_SIMULATE = ("matplotlib", "scipy.stats", "rclpy", "dask", "pyarrow", "rosbags", "mcap")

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


def test_simulate_imports_only_what_it_uses():
    argv = ["simulate", "--duration", "0.01", "--torque-pulse", "1,0.005"]
    status, loaded = loaded_after(argv, list(NOT_FOR_SIMULATE) + ["numba"])
    assert status == 0
    assert loaded == ["numba"]          # the compiled core: the probe sees what it reports


def test_every_entry_of_the_table_loads_its_command():
    for entry in cli.COMMANDS:
        command = cli.load_command(entry)
        assert command.name == entry.name and entry.help and command.description

"""ament_python package setup for viscobeam_ros (pip- and colcon-installable)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "viscobeam_ros"
#: Node executables: `ros2 run viscobeam_ros NAME` -> entry point (viscobeam_ros/ros/composition.py
#: EXECUTABLES lists the same; a test compares them).  A pip install puts the console scripts
#: viscobeam-NAME (underscores as dashes) on PATH; colcon installs them into lib/viscobeam_ros
#: (setup.cfg) beside NAME, a link to scripts/ros2_run_wrapper that starts viscobeam-NAME.
NODES = {
    "simulator": "viscobeam_ros.ros.simulator_node:main",
    "lifecycle_simulator": "viscobeam_ros.ros.lifecycle_simulator:main",
    "pd_controller": "viscobeam_ros.ros.controller_nodes:main_pd",
    "lqg_controller": "viscobeam_ros.ros.controller_nodes:main_lqg",
    "recorder": "viscobeam_ros.ros.recorder_main:main",
    "exciter": "viscobeam_ros.ros.exciter_node:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
        (f"lib/{PACKAGE}", [f"scripts/{name}" for name in NODES]),
    ],
    # 3.10-3.13: the ROS 2 Jazzy wheels (and argparse's private negative-number matcher,
    # see viscobeam_ros/cli/common.py)
    python_requires=">=3.10,<3.14",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "matplotlib>=3.7",
        # bags: message definitions and type hashes (Typestore), reading (AnyReader); the
        # tested minor
        "rosbags>=0.11,<0.12",
        # bags: the MCAP writer; Writer.flush (the recorder's commits) is new in 1.5
        "mcap>=1.5,<2",
        "ruamel.yaml>=0.17",
        "tqdm>=4.66",
        # one BLAS thread for a step's small matrices (viscobeam_ros/sim/blas.py): OpenBLAS's
        # threads otherwise spin on the other core after every set-up
        "threadpoolctl>=3.1",
        # viscobeam sweep: the Dask distributed scheduler (LocalCluster or an existing
        # cluster) and Parquet output with the sweep definition in the schema metadata
        "dask[distributed]>=2024.1",
        "pyarrow>=14",
        # the compiled stepping core (viscobeam_ros/sim/kernels.py): wheels for every
        # supported Python, no compiler needed; 0.59 is the first with Python 3.12
        "numba>=0.59",
        "ros-jazzy-rclpy",
        "ros-jazzy-common-interfaces",
        "ros-jazzy-rmw-fastrtps-cpp",
        # rclpy.lifecycle (the managed simulator) and the controllers' trajectory input
        "ros-jazzy-lifecycle-msgs",
        "ros-jazzy-rcl-lifecycle",
        "ros-jazzy-trajectory-msgs",
    ],
    extras_require={
        "test": ["pytest>=7", "flake8>=6", "import-linter>=2.1", "colcon-common-extensions",
                 "mcap-ros2-support", "hypothesis>=6",
                 # ROS's own URDF parser (urdf_parser_py), to check the robot model
                 "urdfdom-py",
                 # the type check of .ci/run (setup.cfg [mypy]; the checked minor: a new one
                 # may add checks) and SciPy's own stubs (pip picks the newest for the Python)
                 "mypy>=2.5,<2.6", "scipy-stubs"],
        # the optional MuJoCo baseline of bench/bench_speed.py (bench/mujoco_peer.py; the
        # measured version, MuJoCo 4 renamed parts of its API)
        "bench": ["mujoco>=4.0.1,<5"],
    },
    zip_safe=True,
    maintainer="viscobeam_ros maintainers",
    maintainer_email="maintainers@viscobeam.example.org",
    description="HIL simulator of a viscoelastic single-link flexible manipulator (ROS 2)",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "viscobeam = viscobeam_ros.cli.main:main",
            *(f"viscobeam-{name.replace('_', '-')} = {target}" for name, target in NODES.items()),
        ],
    },
)

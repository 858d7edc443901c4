"""kinetosis_ros: ament_python package, installable with pip or colcon.

Executables for ``ros2 run kinetosis_ros <node>`` must live in ``<prefix>/lib/kinetosis_ros``.
colcon puts console scripts there through ``setup.cfg``; pip puts them in ``<venv>/bin``.  So
the package also ships tiny wrapper scripts through ``data_files`` into ``lib/kinetosis_ros``,
with the installing interpreter in their shebang, which makes a pip-installed venv usable as an
ament prefix (``AMENT_PREFIX_PATH=<venv>``).  An editable install (``pip install -e``) gets
no data_files; ``kinetosis ros-install`` (run by scripts/bootstrap.sh) writes the same files.
"""
import os
import sys
from glob import glob

from setuptools import find_packages, setup

# Read the executables table without importing the package (its dependencies may be missing).
_executables = {}
with open(os.path.join("kinetosis_ros", "executables.py"), encoding="utf-8") as f:
    exec(f.read(), _executables)
PACKAGE = _executables["PACKAGE"]
NODES = _executables["NODES"]
WRAPPER_DIR = os.path.join("build", "ros_wrappers")


def write_node_wrappers():
    """Write lib/kinetosis_ros/<node> wrappers that run the node with this interpreter."""
    os.makedirs(WRAPPER_DIR, exist_ok=True)
    paths = []
    for name, module in NODES.items():
        path = os.path.join(WRAPPER_DIR, name)
        with open(path, "w", encoding="utf-8") as f:
            f.write(_executables["wrapper_source"](name, module, sys.executable))
        os.chmod(path, 0o755)
        paths.append(path)
    return paths


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    package_data={PACKAGE: ["data/*.json", "data/*.csv", "data/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.json")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"lib/{PACKAGE}", write_node_wrappers()),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "threadpoolctl>=3",       # one BLAS thread for the synthesis's small matrices
        "control>=0.10",
        "matplotlib>=3.7",
        "numba>=0.59",
        "mcap>=1.1",
        "rosbags>=0.10",
        "pyyaml>=6",
        "tqdm>=4.60",
        "rich>=13",
        # HTML reports: plotly.js, inlined into every page (io/html_report.py says why).
        "plotly>=5",
        # kinetosis view: the Foxglove WebSocket server (foxglove.sdk.v1) and the
        # foxglove.websocket.v1 front for older clients (io/foxglove_ws.py).
        "foxglove-sdk>=0.30",
        "websockets>=12",
    ],
    extras_require={
        # ROS 2 Jazzy Python wheels (PyPI). A sourced ROS 2 install already provides these.
        "ros": [
            "ros-jazzy-rclpy[fastrtps]",
            "ros-jazzy-std-msgs",
            "ros-jazzy-geometry-msgs",
            "ros-jazzy-sensor-msgs",
            "ros-jazzy-nav-msgs",
            "ros-jazzy-diagnostic-msgs",
            "ros-jazzy-rosgraph-msgs",
        ],
        # Flight-log importers (kinetosis import ulog|dataflash).
        "logs": ["pyulog>=1.0", "pymavlink>=2.4"],
        # kinetosis score --out RESULT.parquet
        "parquet": ["pyarrow>=12"],
        # kinetosis score --recursive --scheduler ADDRESS (Dask cluster)
        "fleet": ["dask[distributed]>=2023.1"],
        "test": ["pytest>=7", "pytest-xdist>=3", "pytest-timeout>=2", "hypothesis>=6", "pyulog>=1.0", "pymavlink>=2.4", "pyarrow>=12",
                 "dask[distributed]>=2023.1"],
    },
    zip_safe=True,
    maintainer="kinetosis_ros developers",
    description="Kinetosis-aware rotorcraft AFCS requirements, estimation and ROS 2 tooling",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kinetosis = kinetosis_ros.cli.main:entry",
            *[_executables["console_script"](name) for name in NODES],
        ],
    },
)

"""Round trip: node graph (lock-step, real DDS) -> recorded MCAP bag -> ``kinetosis score`` ==
the FMSS the estimator published live (recorded in the same bag), within 1 %.

The reference is the estimator node's own output; the scored value goes through the bag
reader, the quality checks, the resampler and the chunked models: two independent paths.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from ros_fixtures import isolated_ros_env, ros_domain  # noqa: F401

from kinetosis_ros import contract
from kinetosis_ros.cli.main import main as kinetosis
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.bags import open_bag

pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def graph_bag(tmp_path_factory):
    from ros_fixtures import reserve_domain_id

    domain, lock = reserve_domain_id()
    bag = tmp_path_factory.mktemp("roundtrip") / "graph"
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--duration", "20",
             "--lockstep", "--preset", "ads33", "--turbulence", "heavy", "--record", str(bag),
             "--json"], env=isolated_ros_env(domain), capture_output=True, text=True, timeout=300)
    finally:
        lock.close()
    assert proc.returncode == 0, proc.stderr
    return bag, json.loads(proc.stdout)


def _live_fmss(bag):
    out = {}
    with open_bag(bag) as b:
        for m in ("nonlinear", "linear"):
            series = [(rm.stamp_to_ns(msg.header.stamp), msg.vector.x) for msg in
                      (b.deserialize(r, contract.VECTOR3_STAMPED)
                       for _, _, r in b.raw_messages([f"/kinetosis/fmss/{m}"]))]
            out[m] = np.array(series)
    return out


@pytest.mark.parametrize("source", ["imu", "odometry"])
def test_recorded_graph_scores_like_the_live_estimator(graph_bag, capsys, source, tmp_path):
    bag, graph = graph_bag
    live = _live_fmss(bag)
    argv = ["score", str(bag), "--json", "--out", str(tmp_path / "scored.csv")]
    if source == "odometry":
        argv += ["--odom-topic", "/odom", "--accel-topic", "/accel"]
    assert kinetosis(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["quality"]["gaps"] == 0 and doc["samples"] == len(live["nonlinear"])
    scored = np.genfromtxt(tmp_path / "scored.csv", delimiter=",", names=True)
    for m in ("nonlinear", "linear"):
        assert live[m][-1, 1] > 0  # the turbulence did drive the models
        assert doc["fmss_final"][m] == pytest.approx(live[m][-1, 1], rel=0.01), m
        assert doc["fmss_final"][m] == pytest.approx(graph["fmss_final"][m], rel=0.01), m
        # the whole series, stamp by stamp
        np.testing.assert_array_equal(scored["stamp_ns"].astype(np.int64), live[m][:, 0])
        np.testing.assert_allclose(scored[f"fmss_{m}"], live[m][:, 1], rtol=0.01,
                                   atol=1e-3 * live[m][-1, 1])

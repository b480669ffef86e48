"""A whole simulated episode driven from the ROS 2 side equals the in-process episode's chosen views.

Real estimator and planner processes, the native node (``mua-nbv ros --rmw dds``) between them and a
ROS 2 graph of this run only (rclpy over Fast DDS, its own ``ROS_DOMAIN_ID``). The episode loop
(``sim.episode``) talks to ports that speak ROS 2 alone (``ros_ports``): each fix a ``PointStamped``
(the ``Odometry`` of its stamp back), each depth frame an ``Image`` + ``CameraInfo`` + ``PoseStamped``
triple (its fusion outcome back on ``.../fusion``), each plan a ``GetPlan`` call. The in-process
episode of the same seed and config (``sim.local``) chooses the same candidate at every step, and the
same base goals and completeness (poses cross ROS 2 as quaternions: equal to 1e-9, not to the bit).
A small episode (3 plans, a 160x120 camera) keeps it within about a minute on a loaded machine.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")

from rclpy.serialization import deserialize_message  # noqa: E402
from ros_graph import RosSide, drain  # noqa: E402
from ros_ports import RosEstimatorPort, RosPlannerPort  # noqa: E402
from system_stack import FAST_CONFIG, in_process_run  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from sim.episode import run_episode  # noqa: E402
from sim.report import strip_timing  # noqa: E402
from sim.settings import load_system_config  # noqa: E402

pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.timeout(240)]
ID = "rosepisode"
SEED = 2
CALL_TIMEOUT_S = 60.0

_EPISODE = """
[episode]
iterations = 3

[camera]
width = 160
height = 120
fx = 138.595
fy = 138.595
cx = 80.0
cy = 59.5
"""


def _configs(tmp_path: Path) -> tuple[Path, Path]:
    """The episode's file (the fast planner settings, a small episode and camera) and the node's
    ``[ros]`` table: its plan limits are the episode's, its seed the episode's seed, depth reliable (no
    lost triple to send again)."""
    episode = tmp_path / "episode.toml"
    episode.write_text(FAST_CONFIG.read_text().replace("[episode]\niterations = 6\n", "") + _EPISODE)
    v_max, w_max = load_system_config(episode).limits
    ros = tmp_path / "ros.toml"
    ros.write_text(
        f'[ros]\ntargets = ["{ID}"]\nrobots = ["{ID}"]\ndepth_reliable = true\nplan_timeout_s = 30.0\n'
        f"plan_limits = [{v_max!r}, {w_max!r}]\nplan_seed = {SEED}\n"
    )
    return episode, ros


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A domain of this run only (children inherit it), so parallel runs never see each other."""
    domain = 1 + uuid.uuid4().int % 200
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain


def test_an_episode_driven_from_ros2_equals_the_in_process_episode(
    services, probe_factory, tmp_path: Path, ros_domain: int
) -> None:
    cfg_path, ros_path = _configs(tmp_path)
    cfg = load_system_config(cfg_path)
    assert cfg.episode.iterations == 3 and cfg.camera.width == 160
    assert cfg.measurement.sigma_m == cfg.estimator.meas_sigma, "PointStamped carries no sigma of its own"
    conf = ("--config", str(cfg_path))
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0", *conf).endpoints[0]
    # a loaded machine may take a while to load the planner's compiled kernels: a wider start-up bound
    planner = services.start_service(
        "planner", "planner", "--connect", e_ep, "--node-id", "p0", *conf, timeout_s=90
    )
    p_ep = planner.endpoints[0]
    r_ep = services.start_service(
        "ros", "ros", "--rmw", "dds", "--connect", e_ep, "--connect", p_ep, "--config", str(ros_path)
    )
    probe = probe_factory([e_ep, p_ep, r_ep.endpoints[0]])
    root = f"/{probe.keys.root}"
    side = RosSide("drone_and_robot")
    try:
        est = RosEstimatorPort(side, root, ID, cfg.estimator.q_c, cfg.estimator.min_speed_mps)
        plan = RosPlannerPort(side, root, ID, CALL_TIMEOUT_S)
        marker_q = side.collect(MarkerArray, f"{root}/robot/{ID}/plan/markers")
        ros = strip_timing(run_episode(cfg, est, plan, seed=SEED, episode_id=ID).to_record())
        arrays = [deserialize_message(raw, MarkerArray) for raw in drain(marker_q, 3, 10.0)]
    finally:
        side.close()
    local = in_process_run(cfg_path, seed=SEED)

    for r, l in zip(ros["iterations"][1:], local["iterations"][1:], strict=True):
        k = r["iteration"]
        assert r["chosen_index"] == l["chosen_index"], (
            f"iteration {k}: {r['chosen_index']} != {l['chosen_index']}"
        )
        np.testing.assert_allclose(r["chosen_pose"], l["chosen_pose"], rtol=0, atol=1e-9, err_msg=f"k={k}")
        assert (r["degraded"], r["degraded_reason"]) == (l["degraded"], l["degraded_reason"]), k
        assert r["expected_score"] == pytest.approx(l["expected_score"], rel=1e-9, abs=1e-12), k
    assert len(ros["completeness"]) == 4
    np.testing.assert_allclose(ros["completeness"], local["completeness"], rtol=0, atol=1e-9)
    # the same fixes reached the estimator: its beliefs (as Odometry carries them) are the in-process ones
    for r, l in zip(ros["iterations"], local["iterations"], strict=True):
        np.testing.assert_allclose(r["belief_mean"][:2], l["belief_mean"][:2], rtol=0, atol=1e-12)
    _plans_are_drawn(arrays, cfg.planner.n_samples)
    counters = probe.status("ros", "ros0", until=lambda s: s["counters"].get("plan.answered", 0) >= 3)[
        "counters"
    ]
    assert counters.get("depth.frames") == 4 and counters.get("plan.failed", 0) == 0, json.dumps(counters)


def _plans_are_drawn(arrays: list, n_samples: int) -> None:  # type: ignore[type-arg]
    """Every plan's MarkerArray has the candidates, the choice, the predicted belief and its Monte Carlo
    samples; the proxy once the planner has published a map (after its first plan)."""
    assert len(arrays) == 3, f"{len(arrays)} MarkerArrays for 3 plans"
    for arr in arrays:
        by_ns = {m.ns: m for m in arr.markers[1:]}
        assert {"candidates", "chosen", "frustum", "belief", "samples"} <= set(by_ns), sorted(by_ns)
        assert len(by_ns["samples"].points) == n_samples
    assert any(m.ns.startswith("proxy_") for m in arrays[-1].markers), "no proxy drawn on the last plan"

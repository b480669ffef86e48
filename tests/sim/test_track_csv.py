"""Recorded tracks (``trajectory.kind = "csv"``): a written family reads back with the same poses,
interpolation between rows, the heading without yaw, and one-line errors for malformed files."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapping.geometry import wrap_angle as wrap
from sim.errors import SimConfigError
from sim.runner import ExperimentRequest, _flag_tables
from sim.track_csv import TrackFileError, load_track, read_track, write_track
from sim.trajectories import TrajectoryConfig, episode_time_range, make_trajectory

RANGE = episode_time_range(3, 10, 1.0)
ROOT = Path(__file__).resolve().parents[2]


FAMILIES = ["bounce", "stop_and_go", "forward_backward", "curved_bounce", "cv_random", "s_curve"]


@pytest.mark.parametrize("kind", FAMILIES)
def test_a_family_written_to_csv_reads_back_with_the_same_poses(kind: str, tmp_path: Path) -> None:
    family = make_trajectory(TrajectoryConfig(kind=kind), np.random.default_rng(7), RANGE)  # type: ignore[arg-type]
    ts = np.arange(RANGE[0], RANGE[1] + 1e-9, 0.25)
    truth = np.array([family.state(float(t)) for t in ts])
    path = write_track(tmp_path / "track.csv", truth, ts)
    track = make_trajectory(TrajectoryConfig(kind="csv", csv_path=str(path)), None, RANGE)
    back = np.array([track.state(float(t)) for t in ts[:-1]])
    np.testing.assert_allclose(back[:, :2], truth[:-1, :2], atol=1e-12)
    np.testing.assert_allclose(wrap(back[:, 4] - truth[:-1, 4]), 0.0, atol=1e-12)
    # Between rows: linear in position, the chord as the velocity.
    mid = track.state(float(ts[3] + 0.125))
    np.testing.assert_allclose(mid[:2], 0.5 * (truth[3, :2] + truth[4, :2]), atol=1e-12)
    np.testing.assert_allclose(mid[2:4], (truth[4, :2] - truth[3, :2]) / 0.25, atol=1e-9)


def test_file_time_starts_at_the_episode_range(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("100.0,0,0\n117.0,17,0\n")  # 1 m/s along x, no header, no yaw, a clock origin of 100 s
    track = load_track(path, RANGE)
    assert track.t_range_s == pytest.approx(RANGE)
    x, y, vx, vy, yaw = track.state(0.0)  # episode t = 0 is file t 100 + 5
    assert (x, y, vx, vy, yaw) == pytest.approx((5.0, 0.0, 1.0, 0.0, 0.0))
    np.testing.assert_allclose(track.state(-50.0), [0, 0, 0, 0, 0])  # before the file: at its first row
    np.testing.assert_allclose(track.state(50.0), [17, 0, 0, 0, 0])


def test_without_yaw_the_heading_follows_the_velocity_and_holds_when_still(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    rows = ["t,x,y", "0,0,0", "4,0,0", "8,0,2", "12,0,2", "16,-2,2", "20,-2,2.1"]
    path.write_text("\n".join(rows) + "\n")
    track = load_track(path, (0.0, 20.0))
    yaws = [track.state(t)[4] for t in (1.0, 5.0, 9.0, 13.0, 17.0)]
    # The first interval stands still: it takes the first moving interval's heading (+y).
    assert yaws == pytest.approx([math.pi / 2, math.pi / 2, math.pi / 2, math.pi, math.pi])


def test_yaw_is_interpolated_along_the_shorter_arc(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("# a recorded track\nt,x,y,yaw\n0,0,0,3.0\n1,0,0,-3.0\n\n2,0,0,-3.0\n")
    track = load_track(path, (0.0, 2.0))
    assert abs(float(wrap(track.state(0.5)[4] - math.pi))) == pytest.approx(0.0, abs=1e-12)
    t, xy, yaw = read_track(path)
    assert t.tolist() == [0.0, 1.0, 2.0] and xy.shape == (3, 2) and yaw is not None


MALFORMED = [
    ("t,x,y\n0,0,0\n1,abc,0\n", ":3: x is not a number: 'abc'"),
    ("t,x,y\n0,0,0\n1,nan,0\n", ":3: x is not finite"),
    ("0,0,0\n1,0,0\n1,1,0\n", ":3: t must increase (1.0 after 1.0)"),
    ("0,0,0\n2,0,0\n1,1,0\n", ":3: t must increase"),
    ("t,x,y\n0,0,0\n", ": needs at least 2 rows, got 1"),
    ("t,x,y\n0,0,0\n1,0\n", ":3: expected 3 columns (t,x,y), got 2"),
    ("0,0,0,0\n1,0,0\n", ":2: expected 4 columns (t,x,y,yaw), got 3"),
    ("0,0\n1,0\n", ":1: expected 3 or 4 columns"),
    ("time,x,y\n0,0,0\n", ":1: header must be t,x,y or t,x,y,yaw"),
    ("\n# nothing\n", ": no rows"),
    ("t,x,y\n0,0,0\n1,0,inf\n", ":3: y is not finite"),
]


@pytest.mark.parametrize(("text", "message"), MALFORMED)
def test_a_malformed_file_is_one_line_naming_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrackFileError) as err:
        load_track(path, (0.0, 0.5))
    line = str(err.value)
    assert "\n" not in line and line.startswith(str(path)) and message in line, line


def test_a_short_or_missing_file_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "short.csv"
    path.write_text("0,0,0\n5,1,0\n")
    with pytest.raises(TrackFileError, match=r"lasts 5 s .* needs 17 s"):
        make_trajectory(TrajectoryConfig(kind="csv", csv_path=str(path)), None, RANGE)
    with pytest.raises(TrackFileError, match="cannot read the track file"):
        load_track(tmp_path / "absent.csv", RANGE)
    assert issubclass(TrackFileError, SimConfigError)


def test_the_trajectory_flag_takes_a_csv_path(tmp_path: Path) -> None:
    flags = _flag_tables(ExperimentRequest(preset="smoke", trajectory="tracks/walk.CSV"))
    assert flags["trajectory"]["kind"] == "csv"
    assert Path(flags["trajectory"]["csv_path"]).is_absolute()
    assert _flag_tables(ExperimentRequest(preset="smoke", trajectory="bounce"))["trajectory"] == {
        "kind": "bounce",
        "csv_path": "",
    }


def test_experiment_refuses_a_bad_track_in_one_line_before_running(tmp_path: Path) -> None:
    bad = tmp_path / "walk.csv"
    bad.write_text("t,x,y\n0,0,0\n1,0,zero\n")
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "bridge", "experiment", "--preset", "smoke"),
            *("--trajectory", str(bad), "--out", str(tmp_path / "r"), "--no-progress"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("mua-nbv experiment:")]
    assert len(lines) == 1 and f"{bad}:3: y is not a number: 'zero'" in lines[0]
    assert not (tmp_path / "r").exists()


def test_an_episode_on_a_family_and_on_its_recorded_track_are_the_same(tmp_path: Path) -> None:
    from sim.episode import _STREAM_TRAJECTORY, _rng, make_scene, run_episode
    from sim.local import local_ports
    from sim.settings import system_config_from_mapping

    tables = {
        "sim": {"cache_dir": str(tmp_path / "cache")},
        "episode": {"iterations": 2},
        "planner": {"policy": "tracking"},
        "trajectory": {"kind": "stop_and_go"},
    }
    cfg = system_config_from_mapping(tables)
    ep = cfg.episode
    t_range = episode_time_range(ep.bootstrap_measurements, ep.iterations, ep.dt_s)
    family = make_trajectory(cfg.trajectory, _rng(3, _STREAM_TRAJECTORY), t_range)  # the episode's own
    ts = np.arange(t_range[0], t_range[1] + 1e-9, 0.5)
    path = write_track(tmp_path / "track.csv", np.array([family.state(float(t)) for t in ts]), ts)
    replay = system_config_from_mapping({**tables, "trajectory": {"kind": "csv", "csv_path": str(path)}})
    scene = make_scene(cfg)
    try:
        records = []
        for c in (cfg, replay):
            est, plan = local_ports(c.estimator, c.map, c.planner)
            records.append(run_episode(c, est, plan, seed=3, scene=scene).to_record())
    finally:
        scene.close()
    a, b = records
    # The same fixes (positions at the rows) and the same object poses: the same reconstruction.
    assert a["completeness"] == b["completeness"]
    for ia, ib in zip(a["iterations"], b["iterations"], strict=True):
        sa, sb = ia["object_state"], ib["object_state"]
        np.testing.assert_allclose([sa[0], sa[1]], [sb[0], sb[1]], atol=1e-9)
        assert abs(float(wrap(sa[4] - sb[4]))) < 1e-9

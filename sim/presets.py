"""The experiment presets: the paper's figures and tables, and the studies beyond them.

Every preset randomizes what a real repeat would vary, from the episode seed (``_TRIAL``): the start
azimuth of the robot (uniform over the circle), the phase of a geometric trajectory (where on one
period of the S-curve the object is at t = 0; ``cv_random`` paths are random by construction), the
position-fix noise and the depth noise (σ = 5 mm, per pixel). All methods of one seed share that
scenario, so methods are compared paired by seed (``sim.stats``).
"""

from __future__ import annotations

from typing import Any

from sim.experiments import ExperimentConfig, Setting, merge


def _qc(q: float) -> dict[str, Any]:
    return {"trajectory": {"q_c": q}, "estimator": {"q_c": q}}


def _sigma(s: float) -> dict[str, Any]:
    return {"measurement": {"sigma_m": s}, "estimator": {"meas_sigma": s}}


_TRIAL = {
    "episode": {"start_azimuth_jitter_deg": 180.0},
    "trajectory": {"random_phase": True},
    "sim": {"depth_noise_sigma_m": 0.005},
}

#: Every preset states its range rule (planner.sensor_range, docs/sensor-range.md): "cap" keeps the
#: candidate ellipse within the depth camera's usable stand-off; "paper" is the published rule.
_RANGE_RULE = "cap"
_RANGE_NOTE = (
    f"Range rule \"{_RANGE_RULE}\": the candidate ellipse's semi-axes are capped at the depth camera's "
    "usable stand-off (max_depth less the mapped object's extent and one voxel); set planner.range_rule "
    '= "paper" for the published rule (docs/sensor-range.md).'
)

_BASE = merge(
    {
        "trajectory": {"kind": "cv_random", "q_c": 0.010},
        "estimator": {"q_c": 0.010, "meas_sigma": 0.10},
        "measurement": {"sigma_m": 0.10},
        "episode": {"iterations": 10},
        "planner": {"range_rule": _RANGE_RULE},
    },
    _TRIAL,
)
_S_CURVE = merge(_BASE, {"trajectory": {"kind": "s_curve"}})
#: The Δt = 1 s preset rescaled in time by 3 (the authors' real-world timing: a plan every 3 s, a
#: 5-state smoother window). The object keeps 0.5 m per planning step (1/6 m/s), so the path and the
#: reach per step are the same; velocities shrink by 3, and the white-noise-on-acceleration PSD by 27:
#: q_c Δt³/3 (position) and q_c Δt (velocity, in m²/s²) per step are then those of the Δt = 1 s preset
#: in its own units (estimator.motion.process_noise), so the per-step predictive spread is unchanged.
_QC_REAL = 0.010 / 27.0
_S_CURVE_REAL = merge(
    _S_CURVE,
    {
        "episode": {"dt_s": 3.0},
        "estimator": {"window": 5, "q_c": _QC_REAL},
        "trajectory": {"speed_mps": 0.5 / 3.0, "q_c": _QC_REAL},
    },
)
_THREE = ("mc40", "nonpredictive", "tracking")
#: the box families of moving-target active-mapping benchmarks (sim.motions): label, kind, what it stresses
_MOTIONS = (
    ("bounce", "bounce", "straight runs reflected at the walls of a 4 m x 4 m box"),
    ("stop-and-go", "stop_and_go", "4 s moving (0.5 s ramps), 2 s standing still, along a bounce"),
    ("forward-backward", "forward_backward", "4 s forward, 4 s back on one line; heading flips at reversal"),
    ("curved-bounce", "curved_bounce", "a 3 m circle folded into the box (turning sense flips at walls)"),
)
#: the pre-stated comparisons of docs/experiments.md: mc40 against each of these, paired by seed
_PLAN = ("mc40", "nonpredictive", "tracking", "mean")


def _motion_preset(label: str, kind: str, what: str) -> ExperimentConfig:
    return ExperimentConfig(
        f"motion-{label}",
        f"Motion family {kind}: {what}; mc40 against nonpredictive, tracking and mean",
        _PLAN,
        (Setting(kind),),
        30,
        merge(_BASE, {"trajectory": {"kind": kind}}),
        notes=(
            "The object moves inside the box |x|, |y| <= trajectory.box_half_m (2 m; virtual walls) from a "
            "seeded start point and heading at 0.5 m per 1 s step while moving; the estimator keeps the "
            "paper's constant-velocity prior (q_c = 0.010), which stops, reversals and reflections violate.",
        ),
    )


PRESETS: dict[str, ExperimentConfig] = {
    p.name: p
    for p in (
        ExperimentConfig(
            "paper-process-noise",
            "Fig. sim progress: three methods as the object's process noise grows",
            _THREE,
            tuple(Setting(f"q_c={q:.3f}", _qc(q)) for q in (0.005, 0.010, 0.015)),
            10,
            _BASE,
            notes=(_RANGE_NOTE,),
        ),
        ExperimentConfig(
            "paper-speed",
            "Fig. speed: robot reach per step as a multiple of the object's step",
            ("mc40",),
            tuple(Setting(f"reach={r:g}x", {"episode": {"reach_factor": r}}) for r in (1, 1.5, 2, 3)),
            10,
            _BASE,
            notes=(_RANGE_NOTE,),
        ),
        ExperimentConfig(
            "paper-mc-ablation",
            "Fig. MC ablation: random, predicted mean, MC with N samples",
            ("random", "mean", "mc10", "mc20", "mc40"),
            (Setting("q_c=0.010"),),
            10,
            _BASE,
            notes=(_RANGE_NOTE,),
        ),
        ExperimentConfig(
            "paper-candidate-geometry",
            "Table ring vs ellipse: candidate geometry × scoring method",
            ("random", "mean", "mc40"),
            tuple(Setting(s, {"planner": {"candidate_shape": s}}) for s in ("ring", "ellipse")),
            10,
            _BASE,
            paper={
                "ring": {"random": (61.1, 8.2), "mean": (65.9, 9.1), "mc40": (69.4, 10.7)},
                "ellipse": {"random": (64.8, 6.4), "mean": (67.1, 9.5), "mc40": (70.8, 8.7)},
            },
            notes=(
                "With isotropic measurement noise (sigma^2 I), isotropic process noise (q_c I) and an "
                "isotropic prior, the predictive position covariance is exactly c*I, so sigma_par = "
                "sigma_perp = sqrt(lambda_max): the adaptive ellipse IS the ring and both rows coincide to "
                "the last digit; an anisotropic covariance (a 2x2 measurement covariance) separates them.",
                _RANGE_NOTE,
            ),
        ),
        ExperimentConfig(
            "aniso-candidate-geometry",
            "Ring vs ellipse under anisotropic (along-track) measurement noise: sigma_along = 0.30 m",
            ("mean", "mc40"),
            tuple(Setting(s, {"planner": {"candidate_shape": s}}) for s in ("ring", "ellipse")),
            10,
            merge(_BASE, {"measurement": {"sigma_along_m": 0.30}}),
            notes=(
                "Each fix has R = sigma^2 I + sigma_along^2 h h^T (sigma = 0.10 m, sigma_along = 0.30 m, h "
                "the true heading) and the estimator is given that R per measurement (meas_sigma stays "
                "0.10), so the predictive position covariance is elongated along the track and the adaptive "
                "ellipse differs from the ring (paper-candidate-geometry is the isotropic, degenerate case).",
            ),
        ),
        ExperimentConfig(
            "paper-measurement-noise",
            "Fig. real-world analogue: S-curve (seeded phase, start azimuth), three methods, growing sigma",
            _THREE,
            tuple(Setting(f"sigma={s:.2f}", _sigma(s)) for s in (0.10, 0.15, 0.20)),
            10,
            _S_CURVE,
            notes=(_RANGE_NOTE,),
        ),
        ExperimentConfig(
            "paper-measurement-noise-real",
            "paper-measurement-noise rescaled to the authors' real-world timing: dt = 3 s, smoother "
            "window L = 5, q_c = 0.010/27",
            _THREE,
            tuple(Setting(f"sigma={s:.2f}", _sigma(s)) for s in (0.10, 0.15, 0.20)),
            10,
            _S_CURVE_REAL,
            notes=(
                "What each value models: dt_s = 3 s, the authors' planning period on the robot; window = 5, "
                "their smoother's lag; speed 1/6 m/s, the object's 0.5 m per planning step of "
                "paper-measurement-noise (the same path and reach per step); q_c = 0.010/27 m^2/s^3, the "
                "same motion prior in the slower time (position variance q_c dt^3/3 per step unchanged; "
                "keeping 0.010 would triple the predictive SD and push the ellipse past max_depth); sigma, "
                "the injected position-fix noise of the real-world figure. Not rescaled: the velocity prior "
                "init_vel_var (1 m^2/s^2, broad either way; the bootstrap fixes set the velocity) and the "
                "low-speed heading threshold min_speed_mps (0.05 m/s, below the object's 1/6 m/s).",
                "Geometry: the authors' testbed (a RealSense D435i on a mobile robot, a smaller object) "
                "used r_off = 0.9 m and kappa = 1; this preset keeps the simulation's r_off = 1.7 m and "
                "kappa = 2, sized to the simulated 0.9 m object and the 2.5 m depth range, so only the "
                "timing is the real-world one.",
                _RANGE_NOTE,
            ),
        ),
        ExperimentConfig(
            "sensitivity-reach",
            "Sensitivity: robot reach per step from 0.75x to 3x the object's step, three methods",
            _THREE,
            tuple(Setting(f"reach={r:g}x", {"episode": {"reach_factor": r}}) for r in (0.75, 1, 1.5, 2, 3)),
            10,
            _BASE,
        ),
        ExperimentConfig(
            "sensitivity-offset",
            "Sensitivity: candidate stand-off r_off from 1.2 m to 2.4 m, three methods",
            _THREE,
            tuple(Setting(f"r_off={r:.1f}", {"planner": {"r_off_m": r}}) for r in (1.2, 1.5, 1.7, 2.0, 2.4)),
            10,
            _BASE,
            notes=(
                "The robot starts at r_off from the object; the ground truth stays rendered at 1.7 m.",
                _RANGE_NOTE
                + " Where r_off itself exceeds that stand-off (about 2.0 m for the 0.9 m object), the "
                "ring is pulled in to it, so those rows measure the range-capped planner; with "
                '"paper" their frames are mostly empty.',
            ),
        ),
        ExperimentConfig(
            "frontier-visibility",
            "Visibility-aware frontier (-vis) against the paper's frontier, on the paper's settings",
            ("mc40", "mc40-vis", "nonpredictive", "nonpredictive-vis"),
            (
                *(Setting(f"cv_random q_c={q:.3f}", _qc(q)) for q in (0.005, 0.010, 0.015)),
                *(
                    Setting(f"s_curve sigma={s:.2f}", merge(_sigma(s), {"trajectory": {"kind": "s_curve"}}))
                    for s in (0.10, 0.15, 0.20)
                ),
            ),
            10,
            _BASE,
            notes=(
                "NAME-vis drops the frontier voxels outside every candidate's view-frustum height band "
                "(planner.visibility); compare each -vis row with its NAME row, paired by seed.",
            ),
        ),
        ExperimentConfig(
            "depth-registration",
            "The robot's depth as a pose sensor: scan-to-map registration fused by the smoother",
            ("mc40", "mean", "nonpredictive", "tracking"),
            (
                Setting("registration-off", {"registration": {"mode": "off"}}),
                Setting("registration-on", {"registration": {"mode": "on"}}),
                Setting(
                    "registration-aware",
                    {"registration": {"mode": "on"}, "planner": {"min_overlap": 0.3}},
                ),
            ),
            10,
            merge(
                _BASE,
                {
                    "sim": {"depth_noise_sigma_m": 0.002},
                    # The heading of these paths jitters by ~10 deg/s: q_yaw 0.05 extrapolated the yaw
                    # rate 15-35 deg past the truth and the gate then refused correct registrations.
                    "estimator": {"q_yaw": 0.5},
                },
            ),
            notes=(
                "Run per trajectory (cv_random, circle, wiggle) and object (bunny, duck) with --trajectory "
                "and --object (benchmarks/run_experiments.sh). Completeness is reported in the true, the "
                "estimated and the aligned frame; pose error: the estimated object frame against the truth. "
                "Depth noise 2 mm; estimator q_yaw 0.5 rad^2/s^3 (the heading of these paths jitters).",
            ),
        ),
        *(_motion_preset(*m) for m in _MOTIONS),
        ExperimentConfig(
            "multi-robot",
            "Several robots, one moving object: 1, 2 and 3 robots, coordinated (joint plans) or independent",
            _THREE,
            (
                Setting("R1", {"team": {"robots": 1}}),
                Setting("R2-coordinated", {"team": {"robots": 2}}),
                Setting("R2-independent", {"team": {"robots": 2, "coordinated": False}}),
                Setting("R3-coordinated", {"team": {"robots": 3}}),
                Setting("R3-independent", {"team": {"robots": 3, "coordinated": False}}),
                # two robots starting side by side (30 deg apart on the start circle): where independent
                # robots would want the same views
                Setting("R2-close-coordinated", {"team": {"robots": 2, "start_spread_deg": 30.0}}),
                Setting(
                    "R2-close-independent",
                    {"team": {"robots": 2, "coordinated": False, "start_spread_deg": 30.0}},
                ),
            ),
            30,
            _BASE,
            notes=(
                _RANGE_NOTE,
                "Robots start evenly spread around the object (the first at the random start azimuth) and "
                "share one map; coordinated robots plan jointly (planner.joint: separation 1 m, marginal "
                "scores under the same samples), independent robots each plan alone on the shared map. "
                "Completeness and F-score measure the union of every robot's returns (sim.team_episode).",
            ),
        ),
        ExperimentConfig(
            "multi-target",
            "Two robots, two moving objects: robots assigned to targets by expected gain, or a fixed pairing",
            ("mc40", "nonpredictive"),
            (
                Setting("K2-assignment", {"team": {"robots": 2, "targets": 2}}),
                Setting("K2-fixed", {"team": {"robots": 2, "targets": 2, "assignment": "fixed"}}),
            ),
            30,
            _BASE,
            notes=(
                _RANGE_NOTE,
                "Two targets, each its own path, estimator and map, starting 6 m apart; each robot starts "
                "beside a target drawn from the seed. Assignment: the Hungarian method on every robot's "
                "expected gain per target (planner.assignment, kept until a target's map completes or its "
                "belief degrades); fixed: robot i serves target i. Completeness and F-score: the mean over "
                "the two targets (sim.team_targets).",
            ),
        ),
        ExperimentConfig(
            "smoke",
            "Tiny end-to-end check: 2 methods, 1 setting, 3 iterations",
            ("mc10", "tracking"),
            (Setting("default"),),
            2,
            merge(_BASE, {"episode": {"iterations": 3}}),
        ),
    )
}

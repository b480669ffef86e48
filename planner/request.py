"""The plan request message: what a robot asks the planner (owned by ``planner``, carried on the wire)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The seed-sequence stream of plan seeds (an episode's other streams are 0-2 and 4: ``sim.episode``).
PLAN_SEED_STREAM = 3


def plan_seed(seed: int, iteration: int) -> int:
    """The ``rng_seed`` of the plan of ``iteration`` in the episode of ``seed`` (63-bit, JSON safe)."""
    state = np.random.SeedSequence([seed, PLAN_SEED_STREAM, iteration]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


@dataclass(frozen=True)
class PlanRequest:
    """Ask for the viewpoint to execute at ``t_s + dt_s``.

    ``t_s`` is the planning time t_k (time of the latest measurement), ``robot_pose`` the current base
    pose (x_m, y_m, yaw_rad), ``limits`` (v_max_mps, omega_max_radps). ``rng_seed`` seeds every random
    choice of this plan (Monte Carlo samples, the random policy) so a plan is reproducible wherever it
    is computed. ``policy`` overrides the planner's configured policy when not None.

    ``team`` names the robots of a joint plan (this one included, planning order decided by the
    planner): the planner answers each of their requests for one step from one joint plan
    (``planner.joint``); ``()`` is a single-robot plan. ``target_id`` names the target planned for
    (None: the planner's rule, the robot's own target).
    """

    t_s: float
    dt_s: float
    robot_pose: tuple[float, float, float]
    limits: tuple[float, float]
    rng_seed: int
    iteration: int = 0
    policy: str | None = None
    team: tuple[str, ...] = ()
    target_id: str | None = None

    @property
    def t_exec_s(self) -> float:
        """When the chosen viewpoint is executed: ``t_s + dt_s``."""
        return self.t_s + self.dt_s

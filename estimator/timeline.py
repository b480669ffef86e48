"""The smoother's measurement log over its window, and in-order application of one measurement.

Every accepted measurement is kept while its state is inside the window (the last ``window`` distinct
measurement times), in time order (equal times in arrival order). Applying a log entry to a core
resolves what depends on the state at that moment: a pose's yaw is unwrapped against the predicted map
yaw, and the first pose starts pose tracking with the current nominal heading as the heading prior.
Out-of-order insertion re-applies the log from the core's checkpoint in this same way, so it
reproduces in-order arrival exactly (``Smoother.update`` / ``update_pose``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from estimator.belief import heading_from_velocity
from estimator.measurements import Fix, Measurement, Pose
from estimator.pose_model import ANCHOR, OMEGA, THETA, unwrap_to


@dataclass(frozen=True, eq=False)
class RawPose:
    """A validated pose measurement as received: yaw not yet unwrapped."""

    z: np.ndarray
    cov: np.ndarray


@dataclass(frozen=True, eq=False)
class Entry:
    """One accepted measurement at ``t``; ``heading_before`` is the nominal heading of the belief that
    preceded it (the low-speed fallback chain), recorded when it was last applied."""

    t: float
    meas: Fix | RawPose
    heading_before: float = 0.0


class Core(Protocol):
    """What the timeline needs of a smoother core."""

    @property
    def pose_tracking(self) -> bool: ...

    def mean(self) -> np.ndarray: ...

    def apply(self, t_s: float, m: Measurement) -> None: ...


def resolve(entry: Entry, mean: np.ndarray, tracking: bool, t_core: float, heading: float) -> Measurement:
    """The core measurement of ``entry`` given the core's latest ``mean`` at ``t_core`` and the current
    nominal ``heading``."""
    if isinstance(entry.meas, Fix):
        return entry.meas
    if tracking:
        dt = entry.t - t_core
        predicted = float(mean[THETA] + dt * mean[OMEGA] + mean[ANCHOR][2])
        start = None
    else:
        predicted = start = heading  # heading prior mean; the anchor prior is zero
    z = entry.meas.z.copy()
    z[2] = unwrap_to(float(z[2]), predicted)
    return Pose(z=z, cov=entry.meas.cov, start_heading_rad=start)


def apply_entry(core: Core, entry: Entry, t_core: float, heading: float, min_speed_mps: float) -> float:
    """Apply ``entry`` (time >= ``t_core``, the core's latest time) and return the new nominal heading."""
    core.apply(entry.t, resolve(entry, core.mean(), core.pose_tracking, t_core, heading))
    mean = core.mean()
    return float(heading_from_velocity(mean[2], mean[3], heading, min_speed_mps))


def trim(log: list[Entry], window: int) -> list[Entry]:
    """Drop the oldest state's entries while more than ``window`` distinct times are logged."""
    times = sorted({e.t for e in log})
    if len(times) <= window:
        return log
    cut = times[len(times) - window]
    return [e for e in log if e.t >= cut]

"""Next-best-view planning: candidates, reachability, PB-NBV score, Monte Carlo expectation, policies.

Pure core: may import ``mapping`` and ``estimator.belief``; never zenoh, pybullet, bridge or sim.
"""

"""Simulation: pybullet world, trajectories, robot and camera, the episode loop, experiments, reports.

The only package that imports pybullet. Importing ``sim`` itself is cheap; pybullet is imported by
the modules that render.
"""

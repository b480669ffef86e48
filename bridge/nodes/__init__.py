"""The services: estimator and planner nodes, their state, counters, presence, session opening."""

"""Tools around the services: demo, replay, the simulator participant, process supervision, benchmarks."""

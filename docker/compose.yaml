# Estimator, planner and simulator as three containers talking Zenoh peer-to-peer with explicit
# endpoints (multicast scouting and shared memory are off by default in mua-nbv).
#
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit
#
# The report of the episode lands in ./reports/compose (bind mount). Endpoints come from the
# environment, so the same file runs a split deployment: see docker/README.md.
name: mua-nbv

x-service: &service
  image: ${MUA_IMAGE:-mua-nbv:latest}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: "no"
  init: true          # forwards SIGTERM so the nodes shut down cleanly
  stop_grace_period: 10s

services:
  estimator:
    <<: *service
    command:
      - estimator
      - --listen
      - tcp/0.0.0.0:${MUA_ESTIMATOR_PORT:-7447}
      - --prefix
      - ${MUA_PREFIX:-mua}

  planner:
    <<: *service
    depends_on: [estimator]
    command:
      - planner
      - --listen
      - tcp/0.0.0.0:${MUA_PLANNER_PORT:-7448}
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:7447}
      - --prefix
      - ${MUA_PREFIX:-mua}

  sim:
    <<: *service
    depends_on: [estimator, planner]
    user: "${MUA_UID:-1000}:${MUA_GID:-1000}"
    environment:
      HOME: /tmp            # ground-truth cache (~/.cache/mua-nbv) writable for any MUA_UID
    volumes:
      - ../reports:/reports
    command:
      - sim
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:7447}
      - --connect
      - ${MUA_PLANNER_ENDPOINT:-tcp/planner:7448}
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --seed
      - "${MUA_SEED:-0}"
      - --out
      - /reports/compose

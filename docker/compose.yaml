# Estimator, planner and simulator as three containers talking Zenoh peer-to-peer with explicit
# endpoints (multicast scouting, gossip and shared memory are off by default in mua-nbv).
#
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from sim
#
# (or `make compose`): the stack's exit code is the simulator's, 0 once the episode is done. The report
# (with session.mcap, a ROS 2 recording) lands in ./reports/compose (bind mount; the one-shot `reports`
# service makes that one folder writable for MUA_UID). Endpoints and published ports follow the port
# variables, so the same file runs a split deployment: see docker/README.md. Publishing the ports beyond
# loopback (MUA_BIND=0.0.0.0) without mTLS exposes plain zenoh: add docker/compose.tls.yaml
# (docs/security.md, "Containers").
name: mua-nbv

x-service: &service
  image: ${MUA_IMAGE:-mua-nbv:latest}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: "no"
  init: true          # forwards SIGTERM so the nodes shut down cleanly
  stop_grace_period: 10s
  user: "${MUA_UID:-1000}:${MUA_GID:-1000}"

# alive once the service listens (the planner: after its kernels are loaded); see --ready-file
x-ready: &ready
  test: ["CMD", "test", "-s", "/tmp/ready.json"]
  interval: 2s
  timeout: 2s
  retries: 3
  start_period: 120s

services:
  # Docker creates a missing bind-mount folder as root; the simulator runs as MUA_UID. This one-shot
  # service creates reports/compose and hands that folder (only) over before the simulator starts.
  reports:
    <<: *service
    user: "0:0"
    entrypoint:
      - sh
      - -c
      - mkdir -p /reports/compose && chown ${MUA_UID:-1000}:${MUA_GID:-1000} /reports/compose /state
    command: []
    volumes:
      - ../reports:/reports
      - planner-state:/state   # the planner's checkpoints (it runs as the image's user, uid 1000)

  estimator:
    <<: *service
    ports:            # published for a second host; MUA_BIND=0.0.0.0 opens them beyond this machine
      - "${MUA_BIND:-127.0.0.1}:${MUA_ESTIMATOR_PORT:-7460}:${MUA_ESTIMATOR_PORT:-7460}"
    healthcheck: *ready
    command:
      - estimator
      - --listen
      - tcp/0.0.0.0:${MUA_ESTIMATOR_PORT:-7460}
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --ready-file
      - /tmp/ready.json

  planner:
    <<: *service
    depends_on:
      estimator: {condition: service_started}
      reports: {condition: service_completed_successfully}
    volumes:
      - planner-state:/state   # durable maps: a restarted planner carries on from its checkpoints
    ports:
      - "${MUA_BIND:-127.0.0.1}:${MUA_PLANNER_PORT:-7461}:${MUA_PLANNER_PORT:-7461}"
    healthcheck: *ready
    command:
      - planner
      - --listen
      - tcp/0.0.0.0:${MUA_PLANNER_PORT:-7461}
      - --state-dir
      - /state
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:${MUA_ESTIMATOR_PORT:-7460}}
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --ready-file
      - /tmp/ready.json

  sim:
    <<: *service
    depends_on:
      estimator: {condition: service_healthy}
      planner: {condition: service_healthy}
      reports: {condition: service_completed_successfully}
    environment:
      HOME: /tmp            # ground-truth cache (~/.cache/mua-nbv) writable for any MUA_UID
    volumes:
      - ../reports:/reports
    command:
      - sim
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:${MUA_ESTIMATOR_PORT:-7460}}
      - --connect
      - ${MUA_PLANNER_ENDPOINT:-tcp/planner:${MUA_PLANNER_PORT:-7461}}
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --seed
      - "${MUA_SEED:-0}"
      - --out
      - /reports/compose
      - --record
      - /reports/compose/session.mcap

volumes:
  planner-state: {}

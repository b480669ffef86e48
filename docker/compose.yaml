# Estimator, planner and simulator as three containers talking Zenoh peer-to-peer with explicit
# endpoints (multicast scouting, gossip and shared memory are off by default in mua-nbv).
#
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit
#
# The report of the episode (with session.mcap, a ROS 2 recording) lands in ./reports/compose (bind
# mount, made writable for MUA_UID by the one-shot `reports` service). Endpoints and published ports
# follow the port variables, so the same file runs a split deployment: see docker/README.md.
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
  # Docker creates a missing bind-mount folder as root; the simulator runs as MUA_UID. This one-shot
  # service creates the folder and hands it over before the simulator starts.
  reports:
    <<: *service
    user: "0:0"
    entrypoint: ["sh", "-c", "mkdir -p /reports/compose && chown ${MUA_UID:-1000}:${MUA_GID:-1000} /reports /reports/compose && chown 1000:1000 /state"]
    command: []
    volumes:
      - ../reports:/reports
      - planner-state:/state   # the planner's checkpoints (it runs as the image's user, uid 1000)

  estimator:
    <<: *service
    ports:            # published for a second host; MUA_BIND=0.0.0.0 opens them beyond this machine
      - "${MUA_BIND:-127.0.0.1}:${MUA_ESTIMATOR_PORT:-7447}:${MUA_ESTIMATOR_PORT:-7447}"
    command:
      - estimator
      - --listen
      - tcp/0.0.0.0:${MUA_ESTIMATOR_PORT:-7447}
      - --prefix
      - ${MUA_PREFIX:-mua}

  planner:
    <<: *service
    depends_on:
      estimator: {condition: service_started}
      reports: {condition: service_completed_successfully}
    volumes:
      - planner-state:/state   # durable maps: a restarted planner carries on from its checkpoints
    ports:
      - "${MUA_BIND:-127.0.0.1}:${MUA_PLANNER_PORT:-7448}:${MUA_PLANNER_PORT:-7448}"
    command:
      - planner
      - --listen
      - tcp/0.0.0.0:${MUA_PLANNER_PORT:-7448}
      - --state-dir
      - /state
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:${MUA_ESTIMATOR_PORT:-7447}}
      - --prefix
      - ${MUA_PREFIX:-mua}

  sim:
    <<: *service
    depends_on:
      estimator: {condition: service_started}
      planner: {condition: service_started}
      reports: {condition: service_completed_successfully}
    user: "${MUA_UID:-1000}:${MUA_GID:-1000}"
    environment:
      HOME: /tmp            # ground-truth cache (~/.cache/mua-nbv) writable for any MUA_UID
    volumes:
      - ../reports:/reports
    command:
      - sim
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tcp/estimator:${MUA_ESTIMATOR_PORT:-7447}}
      - --connect
      - ${MUA_PLANNER_ENDPOINT:-tcp/planner:${MUA_PLANNER_PORT:-7448}}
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

# mTLS and access control for the compose stack (recipe: docs/security.md, "Containers"):
#
#   mua-nbv certs --out certs --roles estimator,planner,sim --host estimator --host planner [--host PUBLIC_IP]
#   MUA_UID=$(id -u) MUA_GID=$(id -g) docker compose -f docker/compose.yaml -f docker/compose.tls.yaml \
#       up --build --abort-on-container-exit --exit-code-from sim
#
# Every link is tls/ with the role's certificate and the role's access control (<role>.json5 names its
# certificates relative to its own folder, so the folder works mounted at /certs). The keys are mode
# 0600: run the containers as their owner (MUA_UID/MUA_GID). Only with this file may MUA_BIND=0.0.0.0
# publish the ports beyond this machine.
services:
  estimator:
    volumes:
      - ${MUA_CERTS:-../certs}:/certs:ro
    command:
      - estimator
      - --listen
      - tls/0.0.0.0:${MUA_ESTIMATOR_PORT:-7460}
      - --zenoh-config
      - /certs/estimator.json5
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --ready-file
      - /tmp/ready.json

  planner:
    volumes:
      - ${MUA_CERTS:-../certs}:/certs:ro
    command:
      - planner
      - --listen
      - tls/0.0.0.0:${MUA_PLANNER_PORT:-7461}
      - --state-dir
      - /state
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tls/estimator:${MUA_ESTIMATOR_PORT:-7460}}
      - --zenoh-config
      - /certs/planner.json5
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --ready-file
      - /tmp/ready.json

  sim:
    volumes:
      - ../reports:/reports
      - ${MUA_CERTS:-../certs}:/certs:ro
    command:
      - sim
      - --connect
      - ${MUA_ESTIMATOR_ENDPOINT:-tls/estimator:${MUA_ESTIMATOR_PORT:-7460}}
      - --connect
      - ${MUA_PLANNER_ENDPOINT:-tls/planner:${MUA_PLANNER_PORT:-7461}}
      - --zenoh-config
      - /certs/sim.json5
      - --prefix
      - ${MUA_PREFIX:-mua}
      - --seed
      - "${MUA_SEED:-0}"
      - --out
      - /reports/compose
      - --record
      - /reports/compose/session.mcap

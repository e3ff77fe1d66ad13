# The team of comm-failure.toml in docker compose (robots 1, 2): a Zenoh router, the
# world and one service per robot, all clients of the router. Written by
#   rolecast compose scenarios/manipulation/comm-failure.toml
# Run it (the image is built once; the world's summary comes last, its exit code is
# the run's; a robot container that dies is reported and the team goes on):
#   docker-compose build && docker-compose run --rm world; docker-compose down
# Settings: SEED, LOSS, LOSS_KINDS (events,acks,states), RTF; BASE=IMAGE builds on a
# local base image (scripts/docker-base.sh makes one from Debian's packages).
# A secured team: rolecast team keys SCENARIO --out keys, then ROLECAST_KEYS=/keys.
# Live view: EXTRAS=record RERUN_URL=rerun+http://viewer:9876/proxy, with
#   docker-compose --profile viewer up -d viewer   (http://127.0.0.1:9090)
version: "3.9"

x-rolecast: &rolecast
  image: rolecast:latest
  environment:
    ZENOH_CONFIG: ${ZENOH_CONFIG:-}
    ROLECAST_KEYS: ${ROLECAST_KEYS:-}
    ROLECAST_AUTH: ${ROLECAST_AUTH:-tls}
    ROLECAST_RERUN_URL: ${RERUN_URL:-}
  volumes:
    - ${KEYS_DIR:-./keys}:/keys:ro
  init: true
  stop_grace_period: 5s

services:
  router:
    <<: *rolecast
    build:
      context: "."
      args:
        BASE: ${BASE:-python:3.11-slim}
        EXTRAS: ${EXTRAS:-}
    command:
      - "router"
      - "--listen"
      - "tcp/0.0.0.0:7447"
    expose:
      - "7447"

  robot1:
    <<: *rolecast
    depends_on:
      - router
    command:
      - "robot"
      - "--id=1"
      - "scenarios/manipulation/comm-failure.toml"
      - "--mode=client"
      - "--connect=tcp/router:7447"
      - "--rtf=${RTF:-1}"
      - "--seed=${SEED:-1}"
      - "--loss=${LOSS:-0}"
      - "--loss-kinds=${LOSS_KINDS:-events,acks}"

  robot2:
    <<: *rolecast
    depends_on:
      - router
    command:
      - "robot"
      - "--id=2"
      - "scenarios/manipulation/comm-failure.toml"
      - "--mode=client"
      - "--connect=tcp/router:7447"
      - "--rtf=${RTF:-1}"
      - "--seed=${SEED:-1}"
      - "--loss=${LOSS:-0}"
      - "--loss-kinds=${LOSS_KINDS:-events,acks}"

  world:
    <<: *rolecast
    depends_on:
      - router
      - robot1
      - robot2
    command:
      - "world"
      - "scenarios/manipulation/comm-failure.toml"
      - "--mode=client"
      - "--connect=tcp/router:7447"
      - "--rtf=${RTF:-1}"
      - "--seed=${SEED:-1}"
      - "--loss=${LOSS:-0}"
      - "--loss-kinds=${LOSS_KINDS:-events,acks}"
      - "--robots=1,2"

  viewer:
    image: rolecast-viewer:latest
    build:
      context: "."
      args:
        BASE: ${BASE:-python:3.11-slim}
        EXTRAS: record
    profiles: ["viewer"]
    entrypoint: ["rerun"]
    command: ["--serve-web", "--web-viewer-port", "9090", "--bind", "0.0.0.0"]
    ports:
      - "127.0.0.1:9090:9090"
      - "127.0.0.1:9876:9876"

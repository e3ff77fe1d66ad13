# A team in docker compose: a Zenoh router, the world and one service per robot, all clients
# of the router (containers do not share a loopback, so the router is the meeting point).
#
#   docker-compose up --build --abort-on-container-exit --exit-code-from world
#   SCENARIO=scenarios/manipulation/comm-failure.toml LOSS=0.3 SEED=7 docker-compose up ...
#   (LOSS_KINDS=events,acks,states loses the state broadcasts too)
#   docker-compose --profile viewer up viewer     # optional rerun web viewer on :9090
#
# A secured team: make its keys into ./keys (mounted read-only at /keys in every service) and
# name them in ROLECAST_KEYS; every link is then mutually authenticated TLS, with the team's
# access rules (ROLECAST_AUTH=password: Zenoh's user and password instead, not encrypted):
#
#   rolecast team keys scenarios/manipulation/comm-failure.toml --out keys
#   ROLECAST_KEYS=/keys docker-compose up --build --abort-on-container-exit --exit-code-from world
#
# (KEYS_DIR names another host directory; docker creates an empty ./keys if it is missing.)
# Every Zenoh setting can be overridden by a json5 file: mount it and set ZENOH_CONFIG.
# The robot services match the default scenario's robots (ids 1 and 2); add one per robot.
# Written for the compose file format 3.9 as Debian's docker-compose 1.29 reads it.
version: "3.9"

x-rolecast: &rolecast
  build:
    context: .
  image: rolecast:latest
  environment:
    ZENOH_CONFIG: ${ZENOH_CONFIG:-}
    ROLECAST_KEYS: ${ROLECAST_KEYS:-}
    ROLECAST_AUTH: ${ROLECAST_AUTH:-tls}
  volumes:
    - ${KEYS_DIR:-./keys}:/keys:ro
  init: true
  stop_grace_period: 5s

services:
  router:
    <<: *rolecast
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    expose:
      - "7447"

  world:
    <<: *rolecast
    depends_on:
      - router
    command:
      - world
      - ${SCENARIO:-scenarios/manipulation/comm-failure.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --rtf=${RTF:-1}
      - --seed=${SEED:-1}
      - --loss=${LOSS:-0}
      - --loss-kinds=${LOSS_KINDS:-events,acks}

  robot1:
    <<: *rolecast
    depends_on:
      - router
    command:
      - robot
      - --id=1
      - ${SCENARIO:-scenarios/manipulation/comm-failure.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --rtf=${RTF:-1}
      - --seed=${SEED:-1}
      - --loss=${LOSS:-0}
      - --loss-kinds=${LOSS_KINDS:-events,acks}

  robot2:
    <<: *rolecast
    depends_on:
      - router
    command:
      - robot
      - --id=2
      - ${SCENARIO:-scenarios/manipulation/comm-failure.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --rtf=${RTF:-1}
      - --seed=${SEED:-1}
      - --loss=${LOSS:-0}
      - --loss-kinds=${LOSS_KINDS:-events,acks}

  viewer:
    build:
      context: .
      args:
        EXTRAS: record
    image: rolecast-viewer:latest
    profiles: ["viewer"]
    entrypoint: ["rerun"]
    command: ["--serve-web", "--web-viewer-port", "9090"]
    ports:
      - "9090:9090"
      - "9876:9876"

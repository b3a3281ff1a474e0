# InstructioNet on one workstation: `docker compose up` in deploy/ (deploy/README.md, "Workstation:
# docker compose"). Every service runs the same image, whose entrypoint is `instructionet`; they reach
# each other through the router by its service name, on compose's own bridge network.
#   instructionet keys deploy/keys learner replay evaluator actor     (once: the signing keys)
#   docker compose -f deploy/compose.yaml up --build --scale actor=4
# The build installs the dependencies from the package index, or offline from wheels that
# scripts/docker_wheels.sh prepared in deploy/wheels (deploy/README.md).
# Knobs (environment or deploy/.env), defaults in the commands below: INET_IMAGE, INET_BASE_IMAGE,
# INET_PRESET, INET_RUN, INET_REPLAY_CAPACITY, INET_SAMPLES_PER_INSERT (the preset's rate: rc2-cpu 8),
# INET_REPLAY_MIN_SIZE, INET_REPLAY_TOLERANCE, INET_LEARNER_DEVICE, INET_PUBLISH_EVERY,
# INET_EVAL_EPISODES, INET_EVAL_EVERY.
# A GPU learner: add compose.gpu.yaml. Actor boxes on other machines: add compose.remote.yaml. Host
# networking on 127.0.0.1 (what the tests run): add compose.host.yaml.

x-service: &service
  image: ${INET_IMAGE:-instructionet:latest}
  # Every service names the same build, so `up --build` works whichever service compose builds first.
  build:
    context: ..
    dockerfile: deploy/Dockerfile
    args:
      BASE_IMAGE: ${INET_BASE_IMAGE:-python:3.11-slim-bookworm}
  restart: on-failure
  environment:
    INET_CONNECT: tcp/router:7447
    INET_TRUSTED_KEYS: /run/secrets/trusted_keys
  depends_on: [router]

services:
  router:
    <<: *service
    command: [router, --listen, tcp/0.0.0.0:7447]
    depends_on: []
    # Not published: the services reach it on compose's network. Actor boxes elsewhere: add
    # compose.remote.yaml, which publishes 7447 (a host-network override cannot drop a published port).

  replay:
    <<: *service
    secrets: [trusted_keys, replay_key]
    command:
      - replay
      - --signing-key=/run/secrets/replay_key
      - --run=${INET_RUN:-default}
      - --dir=/data/replay
      - --capacity=${INET_REPLAY_CAPACITY:-8192}
      - --samples-per-insert=${INET_SAMPLES_PER_INSERT:-8}
      - --min-size=${INET_REPLAY_MIN_SIZE:-1024}
      - --tolerance=${INET_REPLAY_TOLERANCE:-2048}
      - --metrics-addr=0.0.0.0
    volumes: [replay:/data/replay]

  learner:
    <<: *service
    secrets: [trusted_keys, learner_key]
    command:
      - learner
      - --signing-key=/run/secrets/learner_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --dir=/data/learner
      - --device=${INET_LEARNER_DEVICE:-auto}
      - --publish-every=${INET_PUBLISH_EVERY:-50}
      - --metrics-addr=0.0.0.0
    volumes: [learner:/data/learner]

  # Scalable: `--scale actor=N`. No container name and no published port, so replicas never clash;
  # Prometheus finds every replica through compose's DNS (prometheus/prometheus.yml).
  actor:
    <<: *service
    secrets: [trusted_keys, actor_key]
    command:
      - actor
      - --signing-key=/run/secrets/actor_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --metrics-addr=0.0.0.0

  evaluator:
    <<: *service
    secrets: [trusted_keys, evaluator_key]
    command:
      - evaluator
      - --signing-key=/run/secrets/evaluator_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --dir=/data/eval
      - --episodes=${INET_EVAL_EPISODES:-5}
      - --every=${INET_EVAL_EVERY:-1}
      - --metrics-addr=0.0.0.0
    volumes: [eval:/data/eval]

  prometheus:
    image: prom/prometheus:v2.53.4
    restart: on-failure
    command: [--config.file=/etc/prometheus/prometheus.yml, --storage.tsdb.path=/prometheus]
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus:/prometheus
    # This host only unless INET_PUBLISH_ADDR says otherwise (0.0.0.0: every interface).
    ports: ["${INET_PUBLISH_ADDR:-127.0.0.1}:9090:9090"]

  grafana:
    image: grafana/grafana:11.6.0
    restart: on-failure
    depends_on: [prometheus]
    environment:
      # A local dashboard: anonymous viewers see it without a login and cannot edit it; no admin
      # account is made, so there is no default admin password to leave unchanged.
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_SECURITY_DISABLE_INITIAL_ADMIN_CREATION: "true"
      GF_USERS_ALLOW_SIGN_UP: "false"
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /etc/grafana/dashboards/instructionet.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/etc/grafana/dashboards:ro
      - grafana:/var/lib/grafana
    ports: ["${INET_PUBLISH_ADDR:-127.0.0.1}:3000:3000"]

# Signed messages (docs/wire.md, Signatures): a key per role and the trusted keys, made once with
#   instructionet keys deploy/keys learner replay evaluator actor
# (INET_KEYS: another folder). Scaled actors share the key "actor", which owns the run ids actor-...
secrets:
  trusted_keys: {file: "${INET_KEYS:-./keys}/trusted.json"}
  replay_key: {file: "${INET_KEYS:-./keys}/replay.key"}
  learner_key: {file: "${INET_KEYS:-./keys}/learner.key"}
  evaluator_key: {file: "${INET_KEYS:-./keys}/evaluator.key"}
  actor_key: {file: "${INET_KEYS:-./keys}/actor.key"}

volumes:
  replay:
  learner:
  eval:
  prometheus:
  grafana:

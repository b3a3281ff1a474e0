# Override: every service on the host's network, listening on 127.0.0.1 only (what `make test-compose`
# runs, on machines where dockerd runs with --bridge=none). Prometheus and Grafana are left out
# (profile "bridge"): run Prometheus on the host with prometheus/prometheus.host.yml.
#   docker compose -f deploy/compose.yaml -f deploy/compose.host.yaml up --scale actor=2
# Ports (environment): INET_ROUTER_PORT 7447, INET_REPLAY_METRICS_PORT 9102, INET_LEARNER_METRICS_PORT
# 9103, INET_EVALUATOR_METRICS_PORT 9104, INET_ACTOR_METRICS_PORTS 9105-9120.
# Scaled actors share the host's ports, so each replica's entrypoint takes the first free port of
# INET_ACTOR_METRICS_PORTS (docker-entrypoint.sh; claimed by a flock in the shared volume actor-ports)
# instead of the fixed 9105.

x-host: &host
  network_mode: host
  environment:
    INET_CONNECT: tcp/127.0.0.1:${INET_ROUTER_PORT:-7447}

services:
  router:
    <<: *host
    command: [router, "--listen=tcp/127.0.0.1:${INET_ROUTER_PORT:-7447}"]

  replay:
    <<: *host
    command:
      - replay
      - --signing-key=/run/secrets/replay_key
      - --run=${INET_RUN:-default}
      - --dir=/data/replay
      - --capacity=${INET_REPLAY_CAPACITY:-8192}
      - --samples-per-insert=${INET_SAMPLES_PER_INSERT:-8}
      - --min-size=${INET_REPLAY_MIN_SIZE:-1024}
      - --tolerance=${INET_REPLAY_TOLERANCE:-2048}
      - --metrics-port=${INET_REPLAY_METRICS_PORT:-9102}
      - --metrics-addr=127.0.0.1

  learner:
    <<: *host
    command:
      - learner
      - --signing-key=/run/secrets/learner_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --dir=/data/learner
      - --device=${INET_LEARNER_DEVICE:-auto}
      - --publish-every=${INET_PUBLISH_EVERY:-50}
      - --metrics-port=${INET_LEARNER_METRICS_PORT:-9103}
      - --metrics-addr=127.0.0.1

  actor:
    network_mode: host
    environment:
      INET_CONNECT: tcp/127.0.0.1:${INET_ROUTER_PORT:-7447}
      INET_METRICS_PORTS: ${INET_ACTOR_METRICS_PORTS:-9105-9120}
      INET_METRICS_PORT_LOCKS: /run/inet-ports
    # Shared by the replicas: the entrypoint's port claims (a flock per port).
    volumes: [actor-ports:/run/inet-ports]
    command:
      - actor
      - --signing-key=/run/secrets/actor_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --metrics-addr=127.0.0.1

  evaluator:
    <<: *host
    command:
      - evaluator
      - --signing-key=/run/secrets/evaluator_key
      - --run=${INET_RUN:-default}
      - --preset=${INET_PRESET:-rc2-cpu}
      - --dir=/data/eval
      - --episodes=${INET_EVAL_EPISODES:-5}
      - --every=${INET_EVAL_EVERY:-1}
      - --metrics-port=${INET_EVALUATOR_METRICS_PORT:-9104}
      - --metrics-addr=127.0.0.1

  prometheus:
    profiles: [bridge]
  grafana:
    profiles: [bridge]

volumes:
  actor-ports:

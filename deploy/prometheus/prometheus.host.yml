# Prometheus on the host, for compose.host.yaml (every service on host networking, 127.0.0.1) and for
# `instructionet up` with its default ports:
#   prometheus --config.file=deploy/prometheus/prometheus.host.yml --web.listen-address=127.0.0.1:9090
# The actors: actors.host.json lists their ports (the first actor takes 9105; in compose.host.yaml
# each scaled replica takes the next free port of 9105-9120). Prometheus re-reads that file on change.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: replay
    static_configs:
      - targets: ["127.0.0.1:9102"]
  - job_name: learner
    static_configs:
      - targets: ["127.0.0.1:9103"]
  - job_name: evaluator
    static_configs:
      - targets: ["127.0.0.1:9104"]
  - job_name: actor
    file_sd_configs:
      - files: ["actors.host.json"]

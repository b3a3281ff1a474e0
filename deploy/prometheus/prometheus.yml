# Prometheus inside compose.yaml's network: every service by its compose name and default metrics port.
# The router serves no metrics (it is a plain zenoh router); the bus bytes are counted by each service.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: replay
    static_configs:
      - targets: ["replay:9102"]
  - job_name: learner
    static_configs:
      - targets: ["learner:9103"]
  - job_name: evaluator
    static_configs:
      - targets: ["evaluator:9104"]
  # `--scale actor=N`: compose's DNS answers the service name with every replica's address.
  - job_name: actor
    dns_sd_configs:
      - names: ["actor"]
        type: A
        port: 9105
        refresh_interval: 5s
  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]

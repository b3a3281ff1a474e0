#!/bin/bash
# `instructionet "$@"`. With INET_METRICS_PORTS=LOW-HIGH set it adds `--metrics-port P`, P the first
# port of that range that nothing on this network listens on: scaled actors on host networking
# (compose.host.yaml) share one network namespace and so cannot all take the default 9105.
set -euo pipefail
if [[ -n "${INET_METRICS_PORTS:-}" ]]; then
    low="${INET_METRICS_PORTS%-*}" high="${INET_METRICS_PORTS#*-}"
    # Replicas start together: a random delay spreads their checks (a port taken in between makes the
    # service fail to bind and exit; compose restarts it and it picks again).
    sleep "0.$((RANDOM % 10))$((RANDOM % 10))"
    for ((port = low; port <= high; port++)); do
        if ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
            echo "docker-entrypoint: metrics on port $port (free in $INET_METRICS_PORTS)" >&2
            exec python3 -m common.cli "$@" --metrics-port "$port"
        fi
    done
    echo "docker-entrypoint: no free port in INET_METRICS_PORTS=$INET_METRICS_PORTS" >&2
    exit 1
fi
exec python3 -m common.cli "$@"

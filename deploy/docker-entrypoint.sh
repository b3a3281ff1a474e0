#!/bin/bash
# `instructionet "$@"`. With INET_METRICS_PORTS=LOW-HIGH set it adds `--metrics-port P`, P the first
# port of that range that no other replica holds and nothing listens on: scaled actors on host
# networking (compose.host.yaml) share one network namespace and so cannot all take the default 9105.
# A replica holds its port by a flock on INET_METRICS_PORT_LOCKS/P.lock (a volume every replica mounts),
# kept open by the service itself (the descriptor survives exec) and released when it exits, so
# replicas that start together never pick the same port, and a restarted one can take its old port.
set -euo pipefail
if [[ -n "${INET_METRICS_PORTS:-}" ]]; then
    low="${INET_METRICS_PORTS%-*}" high="${INET_METRICS_PORTS#*-}"
    locks="${INET_METRICS_PORT_LOCKS:-/run/inet-ports}"
    mkdir -p "$locks"
    for ((port = low; port <= high; port++)); do
        exec 8>"$locks/$port.lock"
        if flock -n 8; then
            if ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
                echo "docker-entrypoint: metrics on port $port (the first free one of $INET_METRICS_PORTS)" >&2
                exec python3 -m cli "$@" --metrics-port "$port"
            fi
            flock -u 8
        fi
        exec 8>&-
    done
    echo "docker-entrypoint: no free port in INET_METRICS_PORTS=$INET_METRICS_PORTS" >&2
    exit 1
fi
exec python3 -m cli "$@"

#!/usr/bin/env bash
# `make test-compose`: deploy/compose.yaml really up. Starts its own dockerd (no iptables, no bridge;
# its socket, pid file and exec root in a temp folder), makes the Debian base image and the wheels,
# builds the image, and runs tests/deploy/compose_check.py (Prometheus on the host, docker-compose up
# with deploy/compose.host.yaml, 1 then 2 actors, checks, figures as one JSON line, down -v). dockerd
# stops and the temp folder goes whatever happens (trap).
#
# Cached between runs in INET_DOCKER_CACHE (default ${XDG_CACHE_HOME:-~/.cache}/instructionet/docker):
# dockerd's data root (images, build cache), the base root file system, the dependency wheels. Only one
# run at a time uses the data root (flock). Needs root, docker.io, docker-compose, debootstrap and
# prometheus (scripts/setup_system.sh installs them).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

export INET_DOCKER_CACHE="${INET_DOCKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/instructionet/docker}"
PYTHON="${PYTHON:-.venv/bin/python}"
IMAGE=instructionet:compose-test
PROJECT="inet-compose-$$"
say() { echo "test_compose: $*" >&2; }

for tool in dockerd docker docker-compose debootstrap prometheus; do
    command -v "$tool" >/dev/null || { say "$tool is missing (scripts/setup_system.sh installs it)"; exit 1; }
done
[[ "$(id -u)" -eq 0 ]] || { say "needs root (dockerd, debootstrap)"; exit 1; }

mkdir -p "$INET_DOCKER_CACHE"
exec 9>"$INET_DOCKER_CACHE/lock"
flock -w 900 9 || { say "another test-compose holds $INET_DOCKER_CACHE/lock"; exit 1; }

work="$(mktemp -d /tmp/inet-compose.XXXXXX)"
export DOCKER_HOST="unix://$work/docker.sock"
dockerd_pid=""
helpers=()  # background processes of the checks after the compose run (the local index, a router, a box)
cleanup() {
    local status=$?
    trap - EXIT INT TERM
    [[ ${#helpers[@]} -gt 0 ]] && kill "${helpers[@]}" 2>/dev/null || true
    if [[ -n "$dockerd_pid" ]] && kill -0 "$dockerd_pid" 2>/dev/null; then
        # compose_check runs `down` itself; this one is for a failure before or around it.
        docker-compose -p "$PROJECT" -f deploy/compose.yaml -f deploy/compose.host.yaml \
            down -v --remove-orphans --timeout 10 >/dev/null 2>&1 || true
        kill "$dockerd_pid"
        for _ in $(seq 60); do kill -0 "$dockerd_pid" 2>/dev/null || break; sleep 0.5; done
        kill -9 "$dockerd_pid" 2>/dev/null || true
    fi
    if [[ $status -ne 0 && -f "$work/dockerd.log" ]]; then
        say "dockerd's last lines:"; tail -15 "$work/dockerd.log" >&2
    fi
    # dockerd leaves its network namespace files mounted under the exec root.
    findmnt -rn -o TARGET | grep -F "$work/" | sort -r | xargs -r -n1 umount -l 2>/dev/null || true
    rm -rf "$work" || say "could not remove $work"
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# overlay2 where the kernel mounts an overlay here (layers and containers cost no copies), else vfs
# (every layer and every container a full copy of the image: minutes more); INET_DOCKER_STORAGE forces one.
storage="${INET_DOCKER_STORAGE:-}"
if [[ -z "$storage" ]]; then
    mkdir -p "$work/probe/"{lower,upper,work,merged}
    if mount -t overlay overlay -o "lowerdir=$work/probe/lower,upperdir=$work/probe/upper,workdir=$work/probe/work" \
        "$work/probe/merged" 2>/dev/null; then
        umount "$work/probe/merged"
        storage=overlay2
    else
        storage=vfs
    fi
    rm -rf "$work/probe"
fi

started=$SECONDS
dockerd --storage-driver="$storage" --iptables=false --ip6tables=false --bridge=none \
    --data-root "$INET_DOCKER_CACHE/dockerd-$storage" --exec-root "$work/exec" --pidfile "$work/dockerd.pid" \
    -H "$DOCKER_HOST" >"$work/dockerd.log" 2>&1 &
dockerd_pid=$!
for _ in $(seq 120); do docker info >/dev/null 2>&1 && break; sleep 0.5; done
docker info >/dev/null || { say "dockerd did not answer on $DOCKER_HOST"; exit 1; }
say "dockerd $dockerd_pid ($storage) on $DOCKER_HOST ($((SECONDS - started)) s)"

base="$(scripts/docker_base.sh | tail -1)"
PIP="${PYTHON%/python}/pip" scripts/docker_wheels.sh deploy/wheels 2> >(grep -v '^WARNING: Location' >&2)
say "docker build $IMAGE from $base"
# The dependency stage gets a tag of its own, so that the prune below keeps it as the next run's cache.
docker build -q --network host --build-arg "BASE_IMAGE=$base" --target venv -t "$IMAGE-venv" \
    -f deploy/Dockerfile . >/dev/null
docker build -q --network host --build-arg "BASE_IMAGE=$base" -t "$IMAGE" -f deploy/Dockerfile . >/dev/null
# The previous run's image, now untagged, goes (with vfs every layer is a full copy).
docker image prune -f >/dev/null
say "image ready ($((SECONDS - started)) s)"

"$PYTHON" -m tests.deploy.compose_check --image "$IMAGE" --work "$work" --project "$PROJECT"
say "compose run passed ($((SECONDS - started)) s)"

# The index route: the same Dockerfile with no wheels in its context installs pyproject.toml's pins
# from a package index. CI has no index it can reach from a build, so a local one stands in: the
# prepared wheels served over HTTP on 127.0.0.1 (pip's find-links), reached through pip's own settings.
index_port="$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
# Helpers get no copy of the lock's descriptor (9>&-): one left behind would hold the next run's flock.
"$PYTHON" -m http.server "$index_port" --bind 127.0.0.1 --directory deploy/wheels/deps >"$work/index.log" 2>&1 9>&- &
index_pid=$!
helpers+=("$index_pid")
for _ in $(seq 50); do (exec 3<>"/dev/tcp/127.0.0.1/$index_port") 2>/dev/null && break; sleep 0.1; done
links="http://127.0.0.1:$index_port/"
docker build -q --network host --build-arg "BASE_IMAGE=$base" --build-arg WHEELS=deploy/no-wheels \
    --build-arg "TORCH_PIP_ARGS=--find-links $links" --build-arg PIP_NO_INDEX=1 --build-arg "PIP_FIND_LINKS=$links" \
    -t "$IMAGE-index" -f deploy/Dockerfile . >/dev/null
kill "$index_pid"
version="$(docker run --rm "$IMAGE-index" --version)"
docker run --rm --entrypoint python3 "$IMAGE-index" -c 'import torch, zenoh, fcl, pyrender; assert "+cpu" in torch.__version__, torch.__version__'
docker rmi -f "$IMAGE-index" >/dev/null
say "the image from an index (no wheels prepared) builds and runs: $version ($((SECONDS - started)) s)"

# An actor box without Docker: the project's wheel and scripts/actor_box.sh join a router (offline here:
# the prepared wheels stand in for the index).
"${PYTHON%/python}/pip" wheel --quiet --no-deps -w "$work/dist" .
router_port="$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
metrics_port="$("$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
"$PYTHON" -m cli router --listen "tcp/127.0.0.1:$router_port" >"$work/box-router.log" 2>&1 9>&- &
router_pid=$!
helpers+=("$router_pid")
INET_VENV="$work/box" PIP_ARGS="--no-index --find-links deploy/wheels/deps" TORCH_PIP_ARGS="" \
    scripts/actor_box.sh "$work"/dist/instructionet-*.whl "tcp/127.0.0.1:$router_port" --preset rc2-cpu \
    --envs 1 --metrics-port "$metrics_port" --status-every 2 >"$work/box.log" 2>&1 9>&- &
box_pid=$!
helpers+=("$box_pid")
steps=0
for _ in $(seq 600); do  # installing torch and the rest from local wheels takes a minute or two
    # Nothing listens until the box has installed and started: curl fails until then.
    steps="$(curl -s "http://127.0.0.1:$metrics_port/metrics" | awk '/^inet_actor_env_steps_total/ {print int($2)}' || true)"
    [[ "${steps:-0}" -gt 0 ]] && break
    kill -0 "$box_pid" 2>/dev/null || break
    sleep 0.5
done
kill "$box_pid" "$router_pid" 2>/dev/null || true
wait "$box_pid" "$router_pid" 2>/dev/null || true
if [[ "${steps:-0}" -le 0 ]]; then
    say "the actor box took no env steps; its log:"; tail -20 "$work/box.log" >&2; exit 1
fi
say "an actor box from the wheel joined the router and stepped ($steps env steps)"
say "passed in $((SECONDS - started)) s"

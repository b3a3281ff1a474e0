#!/usr/bin/env bash
# Wheels for the image, made on the host, for an image build without a package index (offline, CI: pip
# inside a container could not verify the index's TLS here; stack-notes section 9). Without them the
# Dockerfile installs from the index.
#   OUT/deps/     every dependency of pyproject.toml, torch first from the same source as the Makefile's
#                 (this machine's pip config, plus TORCH_PIP_ARGS), cached by the hash of pyproject.toml
# The Dockerfile installs OUT/deps with `pip install --no-index` when it finds wheels there.
#   usage: scripts/docker_wheels.sh [OUT]      (default deploy/wheels)
#   PIP                 the pip to use (default .venv/bin/pip)
#   TORCH_PIP_ARGS      extra pip arguments for torch only, as in the Makefile (a CUDA image: options
#                       that give the CUDA build, and another OUT such as deploy/wheels-cuda)
#   INET_DOCKER_CACHE   cache folder (default ${XDG_CACHE_HOME:-~/.cache}/instructionet/docker)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

OUT="${1:-deploy/wheels}"
PIP="${PIP:-.venv/bin/pip}"
TORCH_PIP_ARGS="${TORCH_PIP_ARGS:-}"
CACHE="${INET_DOCKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/instructionet/docker}"
say() { echo "docker_wheels: $*" >&2; }

# The pinned dependencies, read from pyproject.toml (the one list; nothing is repeated here).
requirements="$("${PIP%/pip}/python" -c '
import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))')"
torch="$(grep -E '^torch[=<>~ ]' <<<"$requirements")"
others="$(grep -vE '^torch[=<>~ ]' <<<"$requirements")"
key="$(printf '%s\n' "$requirements" "$TORCH_PIP_ARGS" | sha256sum | cut -c1-12)"
cached="$CACHE/wheels-$key"

if [[ ! -f "$cached/.complete" ]]; then
    say "pip wheel: $(wc -l <<<"$requirements") pinned dependencies into $cached (once per pyproject.toml)"
    rm -rf "$cached"
    mkdir -p "$cached"
    # shellcheck disable=SC2086  # TORCH_PIP_ARGS is a list of pip options, split on purpose
    "$PIP" wheel --quiet $TORCH_PIP_ARGS -w "$cached" "$torch"
    # --find-links: torch resolves to the wheel just made, never to another build.
    # shellcheck disable=SC2086
    "$PIP" wheel --quiet --find-links "$cached" -w "$cached" $others
    touch "$cached/.complete"
fi

rm -rf "$OUT/deps" "$OUT/app"  # app/: what older versions of this script made
mkdir -p "$OUT/deps"
# Hard links where the cache is on the same file system (no copy of ~700 MB), else a copy.
cp -l "$cached"/*.whl "$OUT/deps/" 2>/dev/null || cp "$cached"/*.whl "$OUT/deps/"
say "$(ls "$OUT/deps" | wc -l) dependency wheels ($(du -sh "$OUT/deps" | cut -f1)) in $OUT/deps"

#!/usr/bin/env bash
# The local Debian base image (no registry is needed): debootstrap --variant=minbase bookworm with
# python3, python3-venv and the EGL/Mesa libraries the renderer needs (libxrender1: pyrender imports
# pyglet, which loads it), imported with `docker import`.
#
# Cached twice: the image is kept when dockerd already has it, and the root file system is kept as a
# tarball in the cache folder, so a fresh dockerd imports it in seconds instead of re-running
# debootstrap (about 30 s and the Debian mirror). The tag carries a hash of this recipe.
#   usage: scripts/docker_base.sh            prints the image's tag on its last line
#   INET_DOCKER_CACHE   cache folder (default ${XDG_CACHE_HOME:-~/.cache}/instructionet/docker)
#   DOCKER_HOST         the dockerd to import into (docker's own variable)
# Needs root (debootstrap) the first time.
set -euo pipefail

SUITE=bookworm
PACKAGES=python3,python3-venv,libegl1,libegl-mesa0,libgl1-mesa-dri,libgl1,libxrender1
CACHE="${INET_DOCKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/instructionet/docker}"
recipe_hash="$(printf '%s\n' "$SUITE" "$PACKAGES" minbase | sha256sum | cut -c1-12)"
TAG="instructionet-base:${SUITE}-${recipe_hash}"
TARBALL="$CACHE/base-${SUITE}-${recipe_hash}.tar"

say() { echo "docker_base: $*" >&2; }

if docker image inspect "$TAG" >/dev/null 2>&1; then
    say "$TAG present"
    echo "$TAG"
    exit 0
fi

mkdir -p "$CACHE"
if [[ ! -s "$TARBALL" ]]; then
    command -v debootstrap >/dev/null || { say "debootstrap is missing (apt-get install debootstrap)"; exit 1; }
    rootfs="$(mktemp -d "$CACHE/rootfs.XXXXXX")"
    trap 'rm -rf "$rootfs" "$TARBALL.part"' EXIT
    say "debootstrap --variant=minbase --include=$PACKAGES $SUITE (once; cached in $TARBALL)"
    debootstrap --variant=minbase --include="$PACKAGES" "$SUITE" "$rootfs" >"$rootfs.log" 2>&1 \
        || { tail -20 "$rootfs.log" >&2; rm -f "$rootfs.log"; exit 1; }
    rm -f "$rootfs.log"
    # What an image never needs: downloaded packages, package lists, docs and man pages.
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
        "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    tar --numeric-owner -C "$rootfs" -cf "$TARBALL.part" .
    mv "$TARBALL.part" "$TARBALL"
    # Tarballs of earlier recipes are never imported again.
    find "$CACHE" -maxdepth 1 -name "base-*.tar" ! -path "$TARBALL" -delete
fi
say "docker import $TARBALL as $TAG"
docker import --change 'ENV LANG=C.UTF-8' --change 'CMD ["/bin/bash"]' "$TARBALL" "$TAG" >/dev/null
# Base images of earlier recipes: untagged (the layers the cached builds use stay until pruned).
docker image ls --format '{{.Repository}}:{{.Tag}}' instructionet-base | grep -vxF "$TAG" | xargs -r docker image rm >/dev/null || true
echo "$TAG"

#!/usr/bin/env bash
# System packages for headless EGL rendering (pyrender on Mesa llvmpipe; no GPU, no X server needed),
# and for the deploy tests: Docker's engine and docker-compose (`make test-compose`), debootstrap (the
# local base image) and Prometheus (its server and promtool; tests/deploy).
#
# Idempotent: installs only what dpkg reports missing, and does nothing (no apt-get update) when
# everything is present. Uses sudo only when not root and sudo exists. Prints what it did.
#   INSTRUCTIONET_SKIP_APT=1   skip this step entirely (you provide the libraries yourself)
set -euo pipefail

PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 docker.io docker-compose debootstrap prometheus)

say() { echo "setup_system: $*"; }

if [[ "${INSTRUCTIONET_SKIP_APT:-0}" == "1" ]]; then
    say "INSTRUCTIONET_SKIP_APT=1, not checking system packages"
    exit 0
fi

if ! command -v dpkg >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1; then
    say "no dpkg/apt-get (not Debian/Ubuntu); make sure EGL + Mesa (libEGL, llvmpipe) are installed." \
        "Rendering tests skip where EGL is absent."
    exit 0
fi

arch="$(dpkg --print-architecture)"
missing=()
# dpkg-query's status alone (a short answer: `dpkg -s | grep -q` can end dpkg with SIGPIPE, which
# pipefail reads as missing); the native architecture first, then the name alone (Architecture: all).
installed() {
    dpkg-query -W -f='${db:Status-Abbrev}' "$1:${arch}" 2>/dev/null | grep -q '^ii' \
        || dpkg-query -W -f='${db:Status-Abbrev}' "$1" 2>/dev/null | grep -q '^ii'
}
for pkg in "${PACKAGES[@]}"; do
    if ! installed "${pkg}"; then
        missing+=("${pkg}")
    fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
    say "system packages already installed (${PACKAGES[*]}); nothing to do"
    exit 0
fi

say "missing: ${missing[*]}"
if [[ "$(id -u)" -eq 0 ]]; then
    SUDO=()
elif command -v sudo >/dev/null 2>&1; then
    SUDO=(sudo)
else
    say "WARNING: not root and no sudo, cannot install them. As root run:"
    say "  apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends ${missing[*]}"
    say "Continuing; rendering tests will skip where EGL is absent, and the deploy tests fail."
    exit 0
fi

say "running: ${SUDO[*]:+${SUDO[*]} }apt-get update"
${SUDO[@]+"${SUDO[@]}"} apt-get update
say "running: ${SUDO[*]:+${SUDO[*]} }apt-get install -y --no-install-recommends ${missing[*]}"
${SUDO[@]+"${SUDO[@]}"} env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}"
say "installed: ${missing[*]}"

#!/usr/bin/env bash
# An actor box without Docker, from a wheel of the project: one command makes a venv, installs the wheel
# with its pinned dependencies (torch's CPU build), and starts an actor that joins the run's router.
#   scripts/actor_box.sh WHEEL ENDPOINT [actor flags...]
#   e.g. scripts/actor_box.sh instructionet-0.1.0-py3-none-any.whl tcp/10.0.0.5:7447 --preset rc2 --envs 8
# The wheel: `pip wheel --no-deps -w dist .` in a checkout. The venv goes to INET_VENV (default
# ~/.local/share/instructionet/venv) and is reused when it already holds this wheel's version.
#   PIP_ARGS   pip options for every package, e.g. "--no-index --find-links WHEELS/" offline
#   TORCH_PIP_ARGS  pip options for torch (default: the CPU build's index; "" for PyPI's CUDA build)
# System libraries: EGL (libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libxrender1 on Debian) for rendering.
set -euo pipefail
[[ $# -ge 2 ]] || { sed -n '2,10p' "$0" >&2; exit 2; }
wheel="$1" endpoint="$2"
shift 2
[[ -f "$wheel" ]] || { echo "actor_box: no such wheel: $wheel" >&2; exit 2; }
venv="${INET_VENV:-${XDG_DATA_HOME:-$HOME/.local/share}/instructionet/venv}"
PIP_ARGS="${PIP_ARGS:-}"
TORCH_PIP_ARGS="${TORCH_PIP_ARGS---index-url https://download.pytorch.org/whl/cpu}"
say() { echo "actor_box: $*" >&2; }

stamp="$venv/.installed-$(basename "$wheel")"
if [[ ! -f "$stamp" ]]; then
    say "installing $(basename "$wheel") into $venv"
    python3 -m venv "$venv"
    # The wheel's torch pin, from its own metadata, goes first from TORCH_PIP_ARGS (an unpinned or
    # PyPI torch would be the CUDA build of several GB on a CPU box).
    torch="$(python3 -c 'import sys, zipfile
w = zipfile.ZipFile(sys.argv[1])
meta = next(n for n in w.namelist() if n.endswith(".dist-info/METADATA"))
print(next(l.split(":", 1)[1].strip() for l in w.read(meta).decode().splitlines()
           if l.startswith("Requires-Dist: torch") and "extra ==" not in l))' "$wheel")"
    # shellcheck disable=SC2086  # the *_ARGS are lists of pip options, split on purpose
    "$venv/bin/pip" install --quiet --disable-pip-version-check $PIP_ARGS $TORCH_PIP_ARGS "$torch"
    # shellcheck disable=SC2086
    "$venv/bin/pip" install --quiet --disable-pip-version-check $PIP_ARGS "$wheel"
    touch "$stamp"
fi
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
exec "$venv/bin/instructionet" actor --connect "$endpoint" "$@"

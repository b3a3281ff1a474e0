#!/usr/bin/env bash
# The GPU checks, for the lent machine (16 cores, one H100/H200, no network, Python 3.12 + torch 2.11):
#   scripts/device_check.sh OUTDIR [STEP...]       (default steps: setup learner render pipeline up)
# Run scripts/device_wheels.sh here first; the device call carries .whl and .gl. Each step prints its one
# JSON line into OUTDIR/STEP.log under its own time limit (LIMITS, 520 s in all: the whole check ends
# within 9 minutes), and OUTDIR/device.json gets, per step, its rc, seconds, limit, last JSON line or its
# error (the log's tail). One step failing does not stop the others.
#   setup     the carried wheels into /tmp/site, the .gl debs into / (only where the NVIDIA driver is),
#             the imports, and EGL: the GPU's (NVIDIA's glvnd vendor) if a probe renders on it, else
#             the image's default EGL vendor (Mesa llvmpipe, if the image has Mesa), else none
#   learner   python3 -m bench.learner --device cuda: the _gpu figures of the small and paper presets
#   render    python3 -m bench.render --quick on the EGL that setup chose (device.json says which)
#   pipeline  python3 -m bench.pipeline --quick --learner cuda --actors 1,2,4,8,14
#   up        instructionet up --preset rc2 --device cuda for 3 minutes (scripts/device_up.py):
#             learner samples/s, env steps/s and policy lag
#   compile   (not a default step) python3 -m bench.learner --device cuda --compile
# Environment: UP_ACTORS (default 8), UP_MINUTES (default 3), PYTHON (default python3).
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1

OUT="${1:?usage: scripts/device_check.sh OUTDIR [STEP...]}"
shift
mkdir -p "$OUT" || exit 1
OUT="$(cd "$OUT" && pwd)"
REPO="$PWD"
PYTHON="${PYTHON:-python3}"
UP_ACTORS="${UP_ACTORS:-8}"
UP_MINUTES="${UP_MINUTES:-3}"

# Seconds per step: every command of a step runs under `timeout` for what is left of its step's limit.
declare -A LIMITS=(
    [setup]=50
    [learner]=80
    [render]=50
    [pipeline]=120
    [up]=220
    [compile]=240
)
DEFAULT_STEPS=(setup learner render pipeline up)
if (($# > 0)); then STEPS=("$@"); else STEPS=("${DEFAULT_STEPS[@]}"); fi

export PYTHONPATH="/tmp/site:$REPO" PYTHONUNBUFFERED=1
NVIDIA_EGL=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
NVIDIA_VULKAN=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
RESULTS="$(mktemp -d)"  # one JSON file per step, merged into device.json after each step
EGL_CHOICE=none
STEP_END=0

limited() {  # "$@" under timeout, for what is left of the current step's limit
    local left=$((STEP_END - $(date +%s)))
    if ((left < 1)); then
        echo "device_check: no time left in this step's limit for: $*"
        return 124
    fi
    timeout -k 5 "$left" "$@"
}

step_setup() {
    local status=0
    rm -f /tmp/egl_gpu.json /tmp/egl_default.json
    limited "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target /tmp/site .whl/*.whl || status=$?
    if [[ -d /usr/local/nvidia ]] && compgen -G ".gl/*.deb" >/dev/null; then
        # The glvnd loaders, into / as the device README says (only there: never on a developer's box).
        for deb in .gl/*.deb; do limited dpkg -x "$deb" / || status=$?; done
        limited ldconfig || status=$?
    fi
    [[ -f "$NVIDIA_VULKAN" ]] && export VK_DRIVER_FILES="$NVIDIA_VULKAN"
    export PYOPENGL_PLATFORM=egl
    local probe='import json; from common.render.renderer import probe; print(json.dumps(probe()))'
    if [[ -f "$NVIDIA_EGL" ]] && __EGL_VENDOR_LIBRARY_FILENAMES="$NVIDIA_EGL" limited "$PYTHON" -c "$probe" \
        >/tmp/egl_gpu.json && ! grep -qi llvmpipe /tmp/egl_gpu.json; then
        export __EGL_VENDOR_LIBRARY_FILENAMES="$NVIDIA_EGL"
        EGL_CHOICE=gpu
    elif limited "$PYTHON" -c "$probe" >/tmp/egl_default.json; then
        grep -qi llvmpipe /tmp/egl_default.json && EGL_CHOICE=llvmpipe || EGL_CHOICE=default
    fi
    cat /tmp/egl_gpu.json /tmp/egl_default.json 2>/dev/null
    EGL_CHOICE="$EGL_CHOICE" limited "$PYTHON" - <<'EOF'
import importlib, json, os, platform
import torch
versions = {}
for name in ("numpy", "zenoh", "fcl", "trimesh", "pyrender", "OpenGL", "gymnasium", "mcap", "zstandard", "msgpack",
             "cryptography", "prometheus_client"):
    try:
        versions[name] = getattr(importlib.import_module(name), "__version__", "imported")
    except Exception as exc:  # noqa: BLE001 - recorded, the next steps say what it costs
        versions[name] = f"error: {type(exc).__name__}: {exc}"
egl = {}
for path in ("/tmp/egl_gpu.json", "/tmp/egl_default.json"):
    try:
        egl[os.path.basename(path)[4:-5]] = json.load(open(path))
    except (OSError, ValueError):
        pass
print(json.dumps({
    "bench": "setup", "python": platform.python_version(), "torch": torch.__version__,
    "cuda": torch.cuda.is_available(),
    "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    "cpus": os.cpu_count(), "egl": os.environ["EGL_CHOICE"], "egl_probes": egl, "imports": versions,
}))
EOF
    local report=$?
    ((status == 0)) || return "$status"
    return "$report"
}

step_learner() { limited "$PYTHON" -m bench.learner --device cuda; }

step_compile() { limited "$PYTHON" -m bench.learner --device cuda --compile; }

step_render() {
    echo "device_check: EGL $EGL_CHOICE (${__EGL_VENDOR_LIBRARY_FILENAMES:-the default vendor of the image})"
    [[ "$EGL_CHOICE" != none ]] || { echo "device_check: no EGL came up in setup"; return 1; }
    limited "$PYTHON" -m bench.render --quick
}

step_pipeline() {
    # The contract of bench.pipeline's GPU schedule; a bench.pipeline without these flags fails here (rc 2).
    limited "$PYTHON" -m bench.pipeline --quick --learner cuda --actors 1,2,4,8,14
}

step_up() {
    local run=/tmp/device_up status
    rm -rf "$run"
    limited "$PYTHON" scripts/device_up.py --out "$run" --minutes "$UP_MINUTES" -- \
        --preset rc2 --device cuda --actors "$UP_ACTORS"
    status=$?
    for log in "$run"/logs/*.log; do  # the services' own logs stay there; their tails come back here
        [[ -f "$log" ]] && { echo "--- tail of $log"; tail -n 15 "$log"; }
    done
    return "$status"
}

record() {  # record NAME RC SECONDS: the step's entry, then device.json from every entry so far
    local extra="{}"
    [[ "$1" == render || "$1" == setup ]] && extra="{\"egl\": \"$EGL_CHOICE\"}"
    "$PYTHON" - "$1" "$2" "$3" "${LIMITS[$1]:-0}" "$OUT/$1.log" "$RESULTS" "$OUT/device.json" "$extra" <<'EOF' ||
import json, pathlib, sys
name, rc, seconds, limit, log, results, device, extra = sys.argv[1:]
lines = pathlib.Path(log).read_text(errors="replace").splitlines() if pathlib.Path(log).exists() else []
found = None
for text in reversed(lines):
    if text.startswith("{"):
        try:
            found = json.loads(text)
            break
        except ValueError:
            continue
entry = {"rc": int(rc), "seconds": float(seconds), "limit_s": int(limit), "log": pathlib.Path(log).name,
         "line": found, **json.loads(extra)}
if int(rc) != 0 or found is None:
    entry["error"] = "timed out" if int(rc) in (124, 137) else "\n".join(lines[-25:])
pathlib.Path(results, f"{name}.json").write_text(json.dumps(entry))
steps = {}
for path in sorted(pathlib.Path(results).glob("*.json"), key=lambda p: p.stat().st_mtime):
    steps[path.stem] = json.loads(path.read_text())
pathlib.Path(device).write_text(json.dumps(steps, indent=1) + "\n")
EOF
        echo "device_check: could not record step $1 (rc $2)" >&2
}

echo "device_check: steps ${STEPS[*]} into $OUT" >&2
for name in "${STEPS[@]}"; do
    if ! declare -F "step_$name" >/dev/null || [[ -z "${LIMITS[$name]:-}" ]]; then
        echo "device_check: unknown step $name" >"$OUT/$name.log"
        record "$name" 2 0
        continue
    fi
    started=$(date +%s.%N)
    STEP_END=$(($(date +%s) + LIMITS[$name]))
    "step_$name" >"$OUT/$name.log" 2>&1
    rc=$?
    seconds=$(awk -v a="$started" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
    echo "device_check: $name rc $rc in $seconds s (limit ${LIMITS[$name]} s)" >&2
    record "$name" "$rc" "$seconds"
done
rm -rf "$RESULTS"
echo "device_check: $OUT/device.json" >&2

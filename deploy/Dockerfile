# One image for every service: `docker run IMAGE <service> ...` runs `instructionet <service> ...`
# (router, replay, learner, actor, evaluator, up; deploy/README.md). Build context: the repository root
# (compose.yaml says so; by hand: `docker build -f deploy/Dockerfile .`); .dockerignore sends only the
# sources, pyproject.toml, the entrypoint and prepared wheels.
#
# Two ways to the dependencies, chosen by what the context holds:
# - a package index (the default): pip installs pyproject.toml's pinned dependencies, torch first with
#   TORCH_PIP_ARGS (the CPU build unless told otherwise), so `docker compose up --build` needs nothing
#   prepared;
# - prepared wheels (offline builds, CI): scripts/docker_wheels.sh puts them in deploy/wheels/deps (or
#   the folder WHEELS names, e.g. deploy/wheels-cuda for a CUDA learner), and pip installs only those,
#   with --no-index.
# BASE_IMAGE: a Debian bookworm image with Python 3.11. The default is the official Python image; the
# tests use the local one that scripts/docker_base.sh makes with debootstrap (it already has python3,
# python3-venv and the EGL libraries, so nothing is installed with apt there).
ARG BASE_IMAGE=python:3.11-slim-bookworm

FROM ${BASE_IMAGE} AS venv
ARG WHEELS=deploy/wheels
ARG TORCH_PIP_ARGS="--index-url https://download.pytorch.org/whl/cpu"
# pip's own settings reach the index route as they are, e.g. a mirror: PIP_INDEX_URL, PIP_TRUSTED_HOST.
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_FIND_LINKS
ARG PIP_NO_INDEX
ARG PIP_TRUSTED_HOST
# The dependencies in their own stage: cached until pyproject.toml (or the wheels) change, and the
# wheels never reach the final image. The wildcard matches nothing when no wheels were prepared.
COPY pyproject.toml ${WHEELS}* /build/
RUN python3 -m venv /opt/instructionet && pip="/opt/instructionet/bin/pip --no-cache-dir --disable-pip-version-check" \
    && if ls /build/deps/*.whl >/dev/null 2>&1; then \
        echo "dependencies: the prepared wheels in ${WHEELS}/deps" \
        && $pip install --no-index /build/deps/*.whl; \
    else \
        echo "dependencies: from the package index (no wheels in ${WHEELS}/deps)" \
        && python3 -c 'import tomllib; print("\n".join(tomllib.load(open("/build/pyproject.toml", "rb"))["project"]["dependencies"]))' >/build/requirements.txt \
        && $pip install $TORCH_PIP_ARGS "$(grep -E '^torch[=<>~ ]' /build/requirements.txt)" \
        && $pip install -r /build/requirements.txt; \
    fi \
    && rm -rf /build

FROM ${BASE_IMAGE}
# Headless rendering (pyrender through EGL on Mesa llvmpipe; pyrender imports pyglet, which loads
# libXrender): installed only where the base lacks it.
RUN packages="libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libxrender1"; \
    if ! dpkg -s $packages >/dev/null 2>&1; then \
        apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $packages \
        && rm -rf /var/lib/apt/lists/*; \
    fi
# Settings before the files: with the vfs storage driver every step copies the whole image, so the steps
# a source change re-runs are kept to the last ones.
ENV PATH=/opt/instructionet/bin:$PATH \
    PYTHONPATH=/opt/instructionet/app \
    PYOPENGL_PLATFORM=egl \
    PYTHONUNBUFFERED=1 \
    PROMETHEUS_DISABLE_CREATED_SERIES=True
WORKDIR /data
ENTRYPOINT ["docker-entrypoint.sh"]
CMD ["--help"]
COPY --from=venv /opt/instructionet /opt/instructionet
COPY deploy/docker-entrypoint.sh /usr/local/bin/docker-entrypoint.sh
# The project's packages on PYTHONPATH, and the version `instructionet --version` reads (a dist-info of
# pyproject.toml's name and version): only these layers are rebuilt when the source changes.
COPY pyproject.toml /opt/instructionet/pyproject.toml
RUN version="$(python3 -c 'import tomllib; print(tomllib.load(open("/opt/instructionet/pyproject.toml", "rb"))["project"]["version"])')" \
    && info="/opt/instructionet/app/instructionet-$version.dist-info" && mkdir -p "$info" \
    && printf 'Metadata-Version: 2.1\nName: instructionet\nVersion: %s\n' "$version" >"$info/METADATA"
COPY cli/ /opt/instructionet/app/cli/
COPY common/ /opt/instructionet/app/common/
COPY services/ /opt/instructionet/app/services/

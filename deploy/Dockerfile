# One image for every service: `docker run IMAGE <service> ...` runs `instructionet <service> ...`
# (router, replay, learner, actor, evaluator, up; deploy/README.md). Build context: deploy/.
#
# The wheels come from the host (scripts/docker_wheels.sh), so the build needs no package index:
#   scripts/docker_wheels.sh && docker build -t instructionet deploy/
# BASE_IMAGE: a Debian bookworm image with Python 3.11. The default is the official Python image; the
# tests use the local one that scripts/docker_base.sh makes with debootstrap (it already has python3,
# python3-venv and the EGL libraries, so nothing is installed with apt there).
# WHEELS: the wheel folder inside the context, e.g. wheels-cuda for a CUDA learner (torch's CUDA build
# bundles its CUDA libraries; the host's NVIDIA container toolkit provides the driver).
ARG BASE_IMAGE=python:3.11-slim-bookworm

FROM ${BASE_IMAGE} AS venv
ARG WHEELS=wheels
# The dependencies in their own stage: cached until pyproject.toml changes, and the wheels themselves
# never reach the final image.
COPY ${WHEELS}/deps/ /wheels/
RUN python3 -m venv /opt/instructionet \
    && /opt/instructionet/bin/pip install --no-cache-dir --no-index --disable-pip-version-check /wheels/*.whl

FROM ${BASE_IMAGE}
ARG WHEELS=wheels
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
COPY docker-entrypoint.sh /usr/local/bin/docker-entrypoint.sh
# The project: the unpacked instructionet wheel on PYTHONPATH (with its dist-info, so `instructionet
# --version` knows it); only this layer is rebuilt when the source changes.
COPY ${WHEELS}/app/ /opt/instructionet/app/

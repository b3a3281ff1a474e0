# Override: the learner on an NVIDIA GPU, from an image built on torch's CUDA wheels.
#   docker compose -f deploy/compose.yaml -f deploy/compose.gpu.yaml up --build
# From the package index, torch comes from PyPI (its Linux wheel is the CUDA build; INET_TORCH_PIP_ARGS
# names another index). Offline: TORCH_PIP_ARGS="<pip options that give torch's CUDA build>"
# scripts/docker_wheels.sh deploy/wheels-cuda first.
# The host needs the NVIDIA driver and container toolkit; torch's CUDA wheels bring the CUDA libraries.
# The learner's --device auto (compose.yaml) takes the GPU once it sees one.
services:
  learner:
    image: ${INET_CUDA_IMAGE:-instructionet:cuda}
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      args:
        BASE_IMAGE: ${INET_BASE_IMAGE:-python:3.11-slim-bookworm}
        WHEELS: deploy/wheels-cuda
        TORCH_PIP_ARGS: ${INET_TORCH_PIP_ARGS:-}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

# Override: the learner on an NVIDIA GPU, from an image built on torch's CUDA wheels.
#   TORCH_PIP_ARGS="<pip options that give torch's CUDA build>" scripts/docker_wheels.sh deploy/wheels-cuda
#   docker compose -f deploy/compose.yaml -f deploy/compose.gpu.yaml up --build
# The host needs the NVIDIA driver and container toolkit; torch's CUDA wheels bring the CUDA libraries.
# The learner's --device auto (compose.yaml) takes the GPU once it sees one.
services:
  learner:
    image: ${INET_CUDA_IMAGE:-instructionet:cuda}
    build:
      context: .
      args:
        BASE_IMAGE: ${INET_BASE_IMAGE:-python:3.11-slim-bookworm}
        WHEELS: wheels-cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

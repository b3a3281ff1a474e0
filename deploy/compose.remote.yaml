# Override: publish the router's port on this host, so that actor boxes elsewhere can join with
# `instructionet actor --connect tcp/THIS-HOST:7447` (deploy/README.md, "Remote actor boxes").
#   docker compose -f deploy/compose.yaml -f deploy/compose.remote.yaml up -d
services:
  router:
    ports: ["7447:7447"]

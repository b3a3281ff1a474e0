# Where every service finds the bus, read as environment variables (cli/args.py): the router's
# Service below. For the secured bus (deploy/README.md) set INET_CONNECT to tls/router:7447 and
# INET_BUS_CONFIG to /etc/instructionet/zenoh/client-mtls.json5, and create the inet-zenoh ConfigMap and
# the inet-tls-<role> Secrets that every pod mounts when they exist.
apiVersion: v1
kind: ConfigMap
metadata:
  name: inet-bus
  labels: {app.kubernetes.io/part-of: instructionet}
data:
  INET_CONNECT: tcp/router:7447
  # The run's public keys, mounted from the Secret inet-keys next to each pod's own signing key.
  INET_TRUSTED_KEYS: /etc/instructionet/keys/trusted.json

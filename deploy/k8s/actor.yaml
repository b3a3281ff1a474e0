# Actors: stateless CPU workers, as many as you like (`kubectl scale deployment/actor --replicas=N`).
# Each runs --envs env copies and the expert, and sends its transitions to the replay over the bus.
# The preset must be the learner's (the policy the weights fit).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: actor
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: actor}
spec:
  replicas: 4
  selector:
    matchLabels: {app.kubernetes.io/component: actor}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: actor}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9105"
        prometheus.io/path: /metrics
    spec:
      containers:
        - name: actor
          image: instructionet:latest
          args: ["actor", "--signing-key", "/etc/instructionet/keys/actor.key", "--preset", "rc2", "--envs", "8", "--threads", "2",
                 "--metrics-addr", "0.0.0.0", "--metrics-port", "9105"]
          envFrom:
            - configMapRef: {name: inet-bus}
          ports:
            - {name: metrics, containerPort: 9105, protocol: TCP}
          resources:
            requests: {cpu: "2", memory: 4Gi}
            limits: {cpu: "2", memory: 8Gi}
          volumeMounts:
            - {name: zenoh, mountPath: /etc/instructionet/zenoh, readOnly: true}
            - {name: tls, mountPath: /etc/instructionet/tls, readOnly: true}
            - {name: keys, mountPath: /etc/instructionet/keys, readOnly: true}
      volumes:
        - name: zenoh
          configMap: {name: inet-zenoh, optional: true}
        - name: tls
          secret: {secretName: inet-tls-actor, optional: true}
        # Its own signing key and the trusted keys only, out of the run's Secret inet-keys
        # (deploy/README.md, "Signed messages"): a pod never holds another role's private key.
        - name: keys
          secret:
            secretName: inet-keys
            defaultMode: 0400
            items:
              - {key: actor.key, path: actor.key}
              - {key: trusted.json, path: trusted.json}

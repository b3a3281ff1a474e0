# The replay service: one replica, its journal on a persistent volume (a restart restores every
# acknowledged transition). Capacity and samples per insert are the rc2 preset's (common/train/config.py:
# replay_size 32768, samples_per_epoch / steps_per_epoch = 2); change them with the learner's --preset.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: replay
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: replay}
spec:
  serviceName: replay
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/component: replay}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: replay}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9102"
        prometheus.io/path: /metrics
    spec:
      containers:
        - name: replay
          image: instructionet:latest
          args: ["replay", "--signing-key", "/etc/instructionet/keys/replay.key", "--dir", "/data/replay", "--capacity", "32768", "--samples-per-insert", "2",
                 "--metrics-addr", "0.0.0.0", "--metrics-port", "9102"]
          envFrom:
            - configMapRef: {name: inet-bus}
          ports:
            - {name: metrics, containerPort: 9102, protocol: TCP}
          resources:
            requests: {cpu: "2", memory: 8Gi}
          volumeMounts:
            - {name: data, mountPath: /data/replay}
            - {name: zenoh, mountPath: /etc/instructionet/zenoh, readOnly: true}
            - {name: tls, mountPath: /etc/instructionet/tls, readOnly: true}
            - {name: keys, mountPath: /etc/instructionet/keys, readOnly: true}
      volumes:
        - name: zenoh
          configMap: {name: inet-zenoh, optional: true}
        - name: tls
          secret: {secretName: inet-tls-replay, optional: true}
        # Its own signing key and the trusted keys only, out of the run's Secret inet-keys
        # (deploy/README.md, "Signed messages"): a pod never holds another role's private key.
        - name: keys
          secret:
            secretName: inet-keys
            defaultMode: 0400
            items:
              - {key: replay.key, path: replay.key}
              - {key: trusted.json, path: trusted.json}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
---
# The StatefulSet's governing Service (headless); the replay is reached over the bus, not through it.
apiVersion: v1
kind: Service
metadata:
  name: replay
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: replay}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/component: replay}
  ports:
    - {name: metrics, port: 9102, targetPort: metrics, protocol: TCP}

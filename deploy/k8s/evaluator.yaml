# The evaluator: test episodes with the policy alone every few weight versions; results.csv and one MCAP
# file per evaluation on its persistent volume.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: evaluator-data
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: evaluator}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 20Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evaluator
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: evaluator}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/component: evaluator}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: evaluator}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9104"
        prometheus.io/path: /metrics
    spec:
      containers:
        - name: evaluator
          image: instructionet:latest
          args: ["evaluator", "--signing-key", "/etc/instructionet/keys/evaluator.key", "--preset", "rc2", "--dir", "/data/eval", "--episodes", "100", "--every", "10",
                 "--metrics-addr", "0.0.0.0", "--metrics-port", "9104"]
          envFrom:
            - configMapRef: {name: inet-bus}
          ports:
            - {name: metrics, containerPort: 9104, protocol: TCP}
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data/eval}
            - {name: zenoh, mountPath: /etc/instructionet/zenoh, readOnly: true}
            - {name: tls, mountPath: /etc/instructionet/tls, readOnly: true}
            - {name: keys, mountPath: /etc/instructionet/keys, readOnly: true}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: evaluator-data}
        - name: zenoh
          configMap: {name: inet-zenoh, optional: true}
        - name: tls
          secret: {secretName: inet-tls-evaluator, optional: true}
        # Its own signing key and the trusted keys only, out of the run's Secret inet-keys
        # (deploy/README.md, "Signed messages"): a pod never holds another role's private key.
        - name: keys
          secret:
            secretName: inet-keys
            defaultMode: 0400
            items:
              - {key: evaluator.key, path: evaluator.key}
              - {key: trusted.json, path: trusted.json}

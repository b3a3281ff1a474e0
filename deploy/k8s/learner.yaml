# The learner: one GPU (nvidia.com/gpu, the NVIDIA device plugin), the CUDA image (deploy/Dockerfile
# with TORCH_PIP_ARGS= or WHEELS=deploy/wheels-cuda), its checkpoint on a persistent volume so that a
# restart resumes with monotonic versions. Recreate: two learners must never share the checkpoint.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: learner-data
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: learner}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 10Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: learner
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: learner}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/component: learner}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: learner}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9103"
        prometheus.io/path: /metrics
    spec:
      containers:
        - name: learner
          image: instructionet:cuda
          args: ["learner", "--signing-key", "/etc/instructionet/keys/learner.key", "--preset", "rc2", "--dir", "/data/learner", "--device", "cuda",
                 "--metrics-addr", "0.0.0.0", "--metrics-port", "9103"]
          envFrom:
            - configMapRef: {name: inet-bus}
          ports:
            - {name: metrics, containerPort: 9103, protocol: TCP}
          resources:
            requests: {cpu: "4", memory: 16Gi}
            limits: {nvidia.com/gpu: 1}
          volumeMounts:
            - {name: data, mountPath: /data/learner}
            - {name: zenoh, mountPath: /etc/instructionet/zenoh, readOnly: true}
            - {name: tls, mountPath: /etc/instructionet/tls, readOnly: true}
            - {name: keys, mountPath: /etc/instructionet/keys, readOnly: true}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: learner-data}
        - name: zenoh
          configMap: {name: inet-zenoh, optional: true}
        - name: tls
          secret: {secretName: inet-tls-learner, optional: true}
        # Its own signing key and the trusted keys only, out of the run's Secret inet-keys
        # (deploy/README.md, "Signed messages"): a pod never holds another role's private key.
        - name: keys
          secret:
            secretName: inet-keys
            defaultMode: 0400
            items:
              - {key: learner.key, path: learner.key}
              - {key: trusted.json, path: trusted.json}

# The zenoh router (`instructionet router`) and the Service every other pod connects to (tcp/router:7447).
# router-external puts the same port on the cluster's edge for actor boxes outside it: use it with the
# mutual-TLS config (deploy/zenoh/router-mtls-acl.json5, args ["router", "--config",
# "/etc/instructionet/zenoh/router-mtls-acl.json5"]), never as plain TCP on a network you don't own.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: router}
    spec:
      containers:
        - name: router
          image: instructionet:latest
          args: ["router", "--listen", "tcp/0.0.0.0:7447"]
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          resources:
            requests: {cpu: "1", memory: 256Mi}
          readinessProbe:
            tcpSocket: {port: zenoh}
            periodSeconds: 5
          volumeMounts:
            - {name: zenoh, mountPath: /etc/instructionet/zenoh, readOnly: true}
            - {name: tls, mountPath: /etc/instructionet/tls, readOnly: true}
      volumes:
        - name: zenoh
          configMap: {name: inet-zenoh, optional: true}
        - name: tls
          secret: {secretName: inet-tls-router, optional: true}
---
apiVersion: v1
kind: Service
metadata:
  name: router
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: router}
spec:
  selector: {app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}
---
apiVersion: v1
kind: Service
metadata:
  name: router-external
  labels: {app.kubernetes.io/part-of: instructionet, app.kubernetes.io/component: router}
spec:
  type: LoadBalancer
  selector: {app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}

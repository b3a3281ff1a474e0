# The dashboards in /etc/grafana/dashboards (compose.yaml mounts deploy/grafana/dashboards there).
apiVersion: 1
providers:
  - name: instructionet
    folder: InstructioNet
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /etc/grafana/dashboards

apiVersion: v1
kind: ConfigMap
metadata:
  name: rowguard-config
  labels:
    app.kubernetes.io/name: rowguard
data:
  rowguard.toml: |
    grpc_addr = "0.0.0.0:50051"
    http_addr = "0.0.0.0:8080"
    log_format = "json"
    drain_timeout_s = 10.0
    [core]
    max_sessions = 2048
    idle_timeout_s = 300.0
    deadline_ms = 50.0
    warm_up = true

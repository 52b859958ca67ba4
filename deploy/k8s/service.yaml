# A ClusterIP service for REST and for gRPC clients that need no affinity (one unary
# Decide per session is rare; sessions are stateful), and a headless service whose DNS
# name resolves to every ready pod, for session-affine client routing: the client opens a
# session on one pod (by its own hash of a vehicle id over the resolved addresses) and sends
# that session's frames to that pod. See docs/DEPLOY.md.
apiVersion: v1
kind: Service
metadata:
  name: rowguard
  labels:
    app.kubernetes.io/name: rowguard
spec:
  selector:
    app.kubernetes.io/name: rowguard
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
    - name: http
      port: 8080
      targetPort: http
---
apiVersion: v1
kind: Service
metadata:
  name: rowguard-pods
  labels:
    app.kubernetes.io/name: rowguard
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: rowguard
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc

# A ClusterIP service behind the session-affine Ingress (ingress.yaml: consistent hashing on
# the x-rowguard-session header), and a headless service whose DNS name resolves to every
# ready pod, for clients that route sessions themselves. See docs/DEPLOY.md.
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

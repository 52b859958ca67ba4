# Session-affine routing through ingress-nginx: every request carrying the same
# x-rowguard-session header goes to the same pod (consistent hashing on the header), so a
# session's frames reach the pod that holds its belief. The shipped clients send the header
# on every call of a session (docs/API.md "Routing"); when a pod goes, its sessions re-hash
# to another and the clients re-create them there (docs/DEPLOY.md "Failover").
# gRPC and REST are two Ingresses because ingress-nginx sets the backend protocol per
# Ingress. gRPC through ingress-nginx needs TLS on the client side (HTTP/2 by ALPN).
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: rowguard-grpc
  labels:
    app.kubernetes.io/name: rowguard
  annotations:
    nginx.ingress.kubernetes.io/backend-protocol: "GRPC"
    nginx.ingress.kubernetes.io/upstream-hash-by: "$http_x_rowguard_session"
    # A Drive stream lives as long as a drive.
    nginx.ingress.kubernetes.io/proxy-read-timeout: "3600"
    nginx.ingress.kubernetes.io/proxy-send-timeout: "3600"
    nginx.ingress.kubernetes.io/proxy-next-upstream: "error timeout"
spec:
  ingressClassName: nginx
  tls:
    - hosts:
        - rowguard-grpc.example.com
      secretName: rowguard-tls
  rules:
    - host: rowguard-grpc.example.com
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: rowguard
                port:
                  name: grpc
---
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: rowguard-rest
  labels:
    app.kubernetes.io/name: rowguard
  annotations:
    nginx.ingress.kubernetes.io/upstream-hash-by: "$http_x_rowguard_session"
    nginx.ingress.kubernetes.io/proxy-next-upstream: "error timeout"
    nginx.ingress.kubernetes.io/proxy-body-size: "16m"
spec:
  ingressClassName: nginx
  tls:
    - hosts:
        - rowguard.example.com
      secretName: rowguard-tls
  rules:
    - host: rowguard.example.com
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: rowguard
                port:
                  name: http

apiVersion: apps/v1
kind: Deployment
metadata:
  name: rowguard
  labels:
    app.kubernetes.io/name: rowguard
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: rowguard
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rowguard
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      # Longer than the service's 10 s drain, so in-flight frames finish on SIGTERM.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: rowguard
          image: rowguard:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["--config", "/etc/rowguard/rowguard.toml"]
          ports:
            - name: grpc
              containerPort: 50051
            - name: http
              containerPort: 8080
          env:
            - name: OTEL_EXPORTER_OTLP_ENDPOINT
              value: http://otel-collector.observability:4317
            - name: OTEL_SERVICE_NAME
              value: rowguard
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          # grpc.health.v1: NOT_SERVING during the QMDP warm-up and from shutdown on.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
              service: rowguard.v1.DecisionService
            periodSeconds: 10
            failureThreshold: 3
          volumeMounts:
            - name: config
              mountPath: /etc/rowguard
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: rowguard-config

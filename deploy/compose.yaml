# rowguard with its observability stack:
#   docker compose -f deploy/compose.yaml up --build
# gRPC :50051, REST :8080, Jaeger UI :16686, Prometheus :9090.
# Three replicas behind nginx (session-affine on x-rowguard-session, docs/DEPLOY.md):
#   docker compose -f deploy/compose.yaml --profile scaled up --build
# gRPC :50061, REST :8090 (through the proxy).
version: "3.8"

x-replica: &replica
  image: rowguard:latest
  environment:
    OTEL_EXPORTER_OTLP_ENDPOINT: http://otel-collector:4317
    OTEL_SERVICE_NAME: rowguard
    ROWGUARD_LOG_FORMAT: json
  read_only: true
  user: "65532:65532"
  depends_on:
    - rowguard
  stop_grace_period: 30s
  profiles: ["scaled"]

services:
  rowguard:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      target: runtime
    image: rowguard:latest
    environment:
      OTEL_EXPORTER_OTLP_ENDPOINT: http://otel-collector:4317
      OTEL_SERVICE_NAME: rowguard
      ROWGUARD_LOG_FORMAT: json
    ports:
      - "50051:50051"
      - "8080:8080"
    read_only: true
    user: "65532:65532"
    depends_on:
      - otel-collector
    stop_grace_period: 30s

  # The scaled stack: three replicas (the image the rowguard service builds) and the proxy.
  rowguard-1: *replica
  rowguard-2: *replica
  rowguard-3: *replica
  proxy:
    image: nginx:1.27-alpine
    command: ["nginx", "-p", "/tmp/", "-c", "/etc/rowguard/nginx.conf", "-g", "daemon off;"]
    volumes:
      - ./proxy/nginx.conf:/etc/rowguard/nginx.conf:ro
    ports:
      - "50061:50051"
      - "8090:8080"
    depends_on:
      - rowguard-1
      - rowguard-2
      - rowguard-3
    profiles: ["scaled"]

  otel-collector:
    image: otel/opentelemetry-collector:0.115.0
    command: ["--config=/etc/otelcol/config.yaml"]
    volumes:
      - ./otel/collector.yaml:/etc/otelcol/config.yaml:ro
    ports:
      - "4317:4317"
    depends_on:
      - jaeger

  jaeger:
    image: jaegertracing/all-in-one:1.63.0
    environment:
      COLLECTOR_OTLP_ENABLED: "true"
    ports:
      - "16686:16686"

  prometheus:
    image: prom/prometheus:v3.0.1
    command: ["--config.file=/etc/prometheus/prometheus.yml"]
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yaml:/etc/prometheus/alerts.yaml:ro
    ports:
      - "9090:9090"
    depends_on:
      - rowguard

  grafana:
    image: grafana/grafana:11.3.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/rowguard.json:/var/lib/grafana/dashboards/rowguard.json:ro
    ports:
      - "3000:3000"
    depends_on:
      - prometheus

# Prometheus scrapes rowguard's /metrics.
global:
  scrape_interval: 5s
rule_files:
  - /etc/prometheus/alerts.yaml
scrape_configs:
  - job_name: rowguard
    metrics_path: /metrics
    static_configs:
      - targets: ["rowguard:8080"]

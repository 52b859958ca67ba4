# Alert rules for rowguard, for Prometheus (or any Alertmanager-fed ruler). Checked in CI
# with `promtool check rules` and exercised with `promtool test rules alerts_test.yaml`.
# Every metric they read exists in a fresh server's /metrics (tests/service/observability.rs).
groups:
  - name: rowguard
    rules:
      - alert: RowguardDegradedShareHigh
        # More than 5 % of the answers are the fallback: deadlines missed, perception dropouts.
        expr: sum by (job) (rate(rowguard_decisions_total{degraded="true"}[5m])) / sum by (job) (rate(rowguard_decisions_total[5m])) > 0.05
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }}: {{ $value | humanizePercentage }} of decisions are degraded fallbacks"
          description: "Degraded answers are STOP/YIELD fallbacks, not decisions. Check rowguard_deadline_misses_total and the stage latencies."
      - alert: RowguardDeadlineMisses
        # More than 1 % of the frames missed their session's deadline.
        expr: sum by (job) (rate(rowguard_deadline_misses_total[5m])) / sum by (job) (rate(rowguard_decisions_total[5m])) > 0.01
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }}: {{ $value | humanizePercentage }} of frames missed their deadline"
          description: "The planning pool is saturated or a planner's settings are too heavy for the deadline (docs/PERFORMANCE.md)."
      - alert: RowguardErrorRateHigh
        # More than 5 % of the requests to the decision API are refused (any code).
        expr: sum by (job) (rate(rowguard_errors_total[5m])) / sum by (job) (rate(rowguard_requests_total{method!~"GET /metrics|GET /healthz|GET /readyz|grpc.health.v1.Health/.*"}[5m])) > 0.05
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }}: {{ $value | humanizePercentage }} of requests are refused"
          description: "See rowguard_errors_total by code: invalid_argument points at a client, resource_exhausted at limits, internal at us."
      - alert: RowguardInternalErrors
        expr: sum by (job) (increase(rowguard_errors_total{code="internal"}[10m])) > 0
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.job }}: internal errors"
          description: "An internal error is a fault of the service; the log has it at warn or error."
      - alert: RowguardNoTraffic
        # Sessions are open but nothing is being decided.
        expr: sum by (job) (rowguard_sessions) > 0 and sum by (job) (rate(rowguard_decisions_total[10m])) == 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }}: sessions open but no decisions for 10 minutes"
          description: "Clients hold sessions but send no frames: a stuck client, or frames not reaching this replica."
      - alert: RowguardDown
        expr: absent(rowguard_build_info)
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "No rowguard replica is scraped"
          description: "Prometheus sees no rowguard_build_info: every replica is down or not scraped."

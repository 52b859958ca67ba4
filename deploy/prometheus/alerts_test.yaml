# `promtool test rules alerts_test.yaml`: each alert fires on the traffic it is for, and
# stays quiet on healthy traffic.
rule_files:
  - alerts.yaml
evaluation_interval: 1m
tests:
  - name: healthy traffic raises nothing
    interval: 1m
    input_series:
      - series: 'rowguard_decisions_total{job="rowguard",planner="qmdp",action="GO",degraded="false"}'
        values: '0+600x30'
      - series: 'rowguard_decisions_total{job="rowguard",planner="qmdp",action="STOP",degraded="true"}'
        values: '0+1x30'
      - series: 'rowguard_deadline_misses_total{job="rowguard",planner="qmdp"}'
        values: '0+1x30'
      - series: 'rowguard_errors_total{job="rowguard",code="not_found"}'
        values: '0+1x30'
      - series: 'rowguard_requests_total{job="rowguard",transport="grpc",method="rowguard.v1.DecisionService/Decide",code="ok"}'
        values: '0+600x30'
      - series: 'rowguard_sessions{job="rowguard"}'
        values: '10x30'
      - series: 'rowguard_build_info{job="rowguard",version="0.1.0"}'
        values: '1x30'
    alert_rule_test:
      - {eval_time: 25m, alertname: RowguardDegradedShareHigh, exp_alerts: []}
      - {eval_time: 25m, alertname: RowguardDeadlineMisses, exp_alerts: []}
      - {eval_time: 25m, alertname: RowguardErrorRateHigh, exp_alerts: []}
      - {eval_time: 25m, alertname: RowguardNoTraffic, exp_alerts: []}
      - {eval_time: 25m, alertname: RowguardDown, exp_alerts: []}
  - name: fallbacks, misses, refusals and silence each raise their alert
    interval: 1m
    input_series:
      - series: 'rowguard_decisions_total{job="rowguard",planner="pomcp",action="GO",degraded="false"}'
        values: '0+100x20 2000x40'
      - series: 'rowguard_decisions_total{job="rowguard",planner="pomcp",action="STOP",degraded="true"}'
        values: '0+20x20 400x40'
      - series: 'rowguard_deadline_misses_total{job="rowguard",planner="pomcp"}'
        values: '0+20x20 400x40'
      - series: 'rowguard_errors_total{job="rowguard",code="internal"}'
        values: '0+10x20 200x40'
      - series: 'rowguard_requests_total{job="rowguard",transport="rest",method="POST /v1/sessions/{session_id}/frames",code="2xx"}'
        values: '0+100x20 2000x40'
      - series: 'rowguard_sessions{job="rowguard"}'
        values: '5x60'
    alert_rule_test:
      - eval_time: 15m
        alertname: RowguardDegradedShareHigh
        exp_alerts:
          - exp_labels: {severity: warning, job: rowguard}
            exp_annotations:
              summary: "rowguard: 16.67% of decisions are degraded fallbacks"
              description: "Degraded answers are STOP/YIELD fallbacks, not decisions. Check rowguard_deadline_misses_total and the stage latencies."
      - eval_time: 15m
        alertname: RowguardDeadlineMisses
        exp_alerts:
          - exp_labels: {severity: warning, job: rowguard}
            exp_annotations:
              summary: "rowguard: 16.67% of frames missed their deadline"
              description: "The planning pool is saturated or a planner's settings are too heavy for the deadline (docs/PERFORMANCE.md)."
      - eval_time: 15m
        alertname: RowguardErrorRateHigh
        exp_alerts:
          - exp_labels: {severity: warning, job: rowguard}
            exp_annotations:
              summary: "rowguard: 10% of requests are refused"
              description: "See rowguard_errors_total by code: invalid_argument points at a client, resource_exhausted at limits, internal at us."
      - eval_time: 15m
        alertname: RowguardInternalErrors
        exp_alerts:
          - exp_labels: {severity: critical, job: rowguard}
            exp_annotations:
              summary: "rowguard: internal errors"
              description: "An internal error is a fault of the service; the log has it at warn or error."
      - eval_time: 50m
        alertname: RowguardNoTraffic
        exp_alerts:
          - exp_labels: {severity: warning, job: rowguard}
            exp_annotations:
              summary: "rowguard: sessions open but no decisions for 10 minutes"
              description: "Clients hold sessions but send no frames: a stuck client, or frames not reaching this replica."
      - eval_time: 50m
        alertname: RowguardDown
        exp_alerts:
          - exp_annotations:
              summary: "No rowguard replica is scraped"
              description: "Prometheus sees no rowguard_build_info: every replica is down or not scraped."
            exp_labels: {severity: critical}

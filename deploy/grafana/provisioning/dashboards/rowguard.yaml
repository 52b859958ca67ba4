# Loads deploy/grafana/rowguard.json (mounted at /var/lib/grafana/dashboards).
apiVersion: 1
providers:
  - name: rowguard
    type: file
    options:
      path: /var/lib/grafana/dashboards

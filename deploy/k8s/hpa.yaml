apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: rowguard
  labels:
    app.kubernetes.io/name: rowguard
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: rowguard
  minReplicas: 2
  maxReplicas: 20
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 60
  behavior:
    # Sessions live on their pod: scale down slowly, so that few are cut.
    scaleDown:
      stabilizationWindowSeconds: 600
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120

apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: rowguard
  labels:
    app.kubernetes.io/name: rowguard
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rowguard

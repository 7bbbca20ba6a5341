# The ingest stream has no TLS: only this deployment's actor pods may reach it.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: pegmarl-learner-ingest
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: learner}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels: {app.kubernetes.io/name: pegmarl, app.kubernetes.io/component: actor}
      ports:
        - {port: 50052, protocol: TCP}

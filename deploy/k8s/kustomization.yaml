apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - learner.yaml
  - actors.yaml
  - network-policy.yaml
configMapGenerator:
  - name: pegmarl-config
    files: [run.toml]

apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: granflux
resources:
  - namespace.yaml
  - secret.yaml
  - coordinator.yaml
  - workers.yaml
images:
  - name: granflux
    newTag: latest

# `kubectl apply -k deploy/k8s` applies them all (deploy/README.md). The images are the ones
# deploy/Dockerfile builds; point them at your registry with `kustomize edit set image` or `images:` here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - bus.yaml
  - router.yaml
  - replay.yaml
  - learner.yaml
  - actor.yaml
  - evaluator.yaml

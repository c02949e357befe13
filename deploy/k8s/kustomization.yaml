# kubectl apply -k deploy/k8s   (set the image: kustomize edit set image grasp-service=<registry>/grasp-service:<tag>)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - networkpolicy.yaml

# Only the robot clients and Prometheus reach the grasp pods; everything else is dropped.
#
# * Robot clients: pods labelled grasp.robot/client: "true" in any namespace labelled
#   grasp.robot/clients: "true" (or in this one), on both ports; and robots outside the cluster
#   from their cell's network (ipBlock: 192.0.2.0/24 is a documentation range that matches
#   nothing: put your robot cell's subnet here).
# * Prometheus: pods labelled app.kubernetes.io/name: prometheus in the namespace named monitoring,
#   on the HTTP port only (it scrapes /metrics).
# kubelet's probes come from the node, which a NetworkPolicy does not block.  Needs a CNI that
# enforces NetworkPolicy (Calico, Cilium, ...); on others this object is accepted and has no effect.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: grasp
  labels:
    app.kubernetes.io/name: grasp
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: grasp
  policyTypes:
    - Ingress
  ingress:
    - from:
        - podSelector:
            matchLabels:
              grasp.robot/client: "true"
        - namespaceSelector:
            matchLabels:
              grasp.robot/clients: "true"
          podSelector:
            matchLabels:
              grasp.robot/client: "true"
        - ipBlock:
            cidr: 192.0.2.0/24
      ports:
        - port: grpc
          protocol: TCP
        - port: http
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
          podSelector:
            matchLabels:
              app.kubernetes.io/name: prometheus
      ports:
        - port: http
          protocol: TCP

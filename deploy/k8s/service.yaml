# Two Services over the same pods.
#
# grasp: a ClusterIP Service for HTTP (one request per connection or short keep-alives balance well
# through kube-proxy) and for gRPC behind an L7 proxy.
#
# grasp-grpc: headless (clusterIP: None), so DNS returns every ready pod's IP.  gRPC runs over
# long-lived HTTP/2 connections that multiplex every call, and kube-proxy balances connections, not
# calls: through a ClusterIP a robot's channel (and each of its streams) stays pinned to one pod, and
# new pods added by the autoscaler get no traffic from existing clients.  Either
#   * clients use this headless name with client-side round robin:
#       grpc.secure_channel("dns:///grasp-grpc.<namespace>.svc.cluster.local:50051", credentials,
#                           options=[("grpc.lb_policy_name", "round_robin")])
#     (and a bounded grpc.max_connection_age_ms on the server side, or a periodic re-resolve, to pick up
#     new pods), or
#   * an L7 proxy that balances per call (Envoy, an Ingress with a gRPC backend, or a service mesh such
#     as Linkerd/Istio) sits in front of the ClusterIP Service.
# A DetectStream is one call: it stays on one pod for its lifetime either way (its frames are ordered).
# Both ports speak TLS (deployment.yaml), so no appProtocol: kubernetes.io/h2c (that is plaintext
# HTTP/2); an L7 proxy in front must originate TLS to the pods, with a client certificate for gRPC.
apiVersion: v1
kind: Service
metadata:
  name: grasp
  labels:
    app.kubernetes.io/name: grasp
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: grasp
  ports:
    - name: http
      port: 8000
      targetPort: http
      protocol: TCP
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
---
apiVersion: v1
kind: Service
metadata:
  name: grasp-grpc
  labels:
    app.kubernetes.io/name: grasp
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: grasp
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP

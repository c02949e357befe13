# The grasp service: HTTP :8000 and gRPC :50051 in one container (image built from the repository's Dockerfile).
# Set the image to where you pushed it.  Probes use the Open Inference Protocol health routes:
# ready once the models are loaded and warm, not ready while draining after SIGTERM.
#
# TLS on both ports, mutual TLS on gRPC and bearer tokens, from three Secrets you create first
# (docs/SERVICE.md#security):
#   kubectl create secret tls grasp-tls --cert=server.crt --key=server.key
#   kubectl create secret generic grasp-client-ca --from-file=ca.crt=robots-ca.crt
#   kubectl create secret generic grasp-tokens --from-file=tokens=tokens.txt
# A changed grasp-tokens reaches the running pods (the kubelet swaps the mounted file and the service
# re-reads it); a new certificate needs a rollout (kubectl rollout restart deployment/grasp).
# The probes ask over HTTPS without a token: kubelet does not verify the certificate, and health and
# /metrics need no token.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: grasp
  labels:
    app.kubernetes.io/name: grasp
    app.kubernetes.io/component: inference
spec:
  replicas: 2
  revisionHistoryLimit: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: grasp
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: grasp
        app.kubernetes.io/component: inference
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/scheme: https
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      # Longer than the service's drain (GRASP_SHUTDOWN_GRACE_S) plus the preStop pause.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001  # the mounted Secrets' files are group-readable (defaultMode 0440)
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: grasp
      containers:
        - name: grasp
          image: grasp-service:0.1.0
          imagePullPolicy: IfNotPresent
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
          env:
            # os.cpu_count() sees the node's cores, not the limit: one onnxruntime session per CPU given.
            - name: GRASP_SESSIONS
              value: "2"
            - name: GRASP_DECODE_THREADS
              value: "2"
            - name: GRASP_SHUTDOWN_GRACE_S
              value: "15"
            - name: GRASP_TLS_CERT_FILE
              value: /etc/grasp/tls/tls.crt
            - name: GRASP_TLS_KEY_FILE
              value: /etc/grasp/tls/tls.key
            - name: GRASP_GRPC_CLIENT_CA_FILE
              value: /etc/grasp/client-ca/ca.crt
            - name: GRASP_ACCESS_TOKENS_FILE
              value: /etc/grasp/tokens/tokens
          resources:
            requests:
              cpu: "2"
              memory: 768Mi
            limits:
              cpu: "2"
              memory: 1536Mi
          startupProbe:
            httpGet:
              path: /v2/health/ready
              port: http
              scheme: HTTPS
            periodSeconds: 2
            failureThreshold: 60  # up to 2 minutes to load and warm the models
          readinessProbe:
            httpGet:
              path: /v2/health/ready
              port: http
              scheme: HTTPS
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /v2/health/live
              port: http
              scheme: HTTPS
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          lifecycle:
            preStop:
              # Keep serving while the endpoint removal reaches every proxy, then SIGTERM drains.
              exec:
                command: ["sleep", "5"]
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: tls
              mountPath: /etc/grasp/tls
              readOnly: true
            - name: client-ca
              mountPath: /etc/grasp/client-ca
              readOnly: true
            - name: tokens
              mountPath: /etc/grasp/tokens
              readOnly: true
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
        - name: tls
          secret:
            secretName: grasp-tls
            defaultMode: 0440
        - name: client-ca
          secret:
            secretName: grasp-client-ca
            defaultMode: 0440
        - name: tokens
          secret:
            secretName: grasp-tokens
            defaultMode: 0440

# The grasp service with Prometheus and Grafana (provisioned datasource and dashboard).
#
#   docker compose -f docker/compose.yaml up --build
#   (or: podman-compose -f docker/compose.yaml up --build)
#
# HTTP API http://localhost:8000 (docs at /docs), gRPC localhost:50051,
# Prometheus http://localhost:9090, Grafana http://localhost:3000 (dashboard "Grasp service",
# anonymous viewer; admin/admin to edit).  docs/OPERATIONS.md describes every panel.
name: grasp

services:
  grasp:
    build:
      context: ..
      dockerfile: Dockerfile
    image: grasp-service:0.1.0
    ports:
      - "8000:8000"
      - "50051:50051"
    environment:
      # One onnxruntime session per core given to the container (os.cpu_count() sees the host's cores).
      GRASP_SESSIONS: "2"
      GRASP_DECODE_THREADS: "2"
    cpus: 2
    ulimits:  # descriptors for the connection budget (the service raises its soft limit to this hard one)
      nofile: {soft: 65536, hard: 65536}
    stop_grace_period: 20s  # SIGTERM: not ready, in-flight work finishes (GRASP_SHUTDOWN_GRACE_S = 10 s)
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v2.53.2
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=7d
    volumes:
      - ./prometheus:/etc/prometheus:ro
      - prometheus-data:/prometheus
    ports:
      - "9090:9090"
    depends_on:
      - grasp
    restart: unless-stopped

  grafana:
    image: grafana/grafana-oss:11.2.2
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /etc/grafana/dashboards/grasp-service.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/etc/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "3000:3000"
    depends_on:
      - prometheus
    restart: unless-stopped

volumes:
  prometheus-data: {}
  grafana-data: {}

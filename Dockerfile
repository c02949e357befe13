# The grasp-detection serving image: onnxruntime, the service (HTTP :8000, gRPC :50051) and the shipped
# ONNX models; no torch (the project is installed with its `serve` extra only).
#
#   docker build -t grasp-service .            (or: buildah bud --format docker -t grasp-service .)
#   docker run --rm -p 8000:8000 -p 50051:50051 grasp-service
#
# Every service setting is a GRASP_* environment variable (service/settings.py), e.g.
# -e GRASP_SESSIONS=2 to match a CPU limit.  docs/OPERATIONS.md has the measured size and the checks.

ARG PYTHON_IMAGE=python:3.11-slim

# ---- build: a virtual environment with the serve dependencies, then the project itself ----
FROM ${PYTHON_IMAGE} AS build
# pip trusts the system CA bundle (where TLS is intercepted, mount the site's bundle over it at build time)
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_CERT=/etc/ssl/certs/ca-certificates.crt
RUN python3 -m venv /opt/venv
WORKDIR /src
# Dependencies first, read from pyproject.toml (core + serve), so code changes reuse this layer.
COPY pyproject.toml ./
RUN python3 -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['serve']))" > requirements-serve.txt \
 && /opt/venv/bin/pip install -r requirements-serve.txt
COPY grasp ./grasp
COPY grasp_rpc ./grasp_rpc
COPY service ./service
RUN /opt/venv/bin/pip install --no-deps . \
 && /opt/venv/bin/pip uninstall -y pip setuptools \
 && /opt/venv/bin/python -c "import importlib.util as u, sys; sys.exit(u.find_spec('torch') is not None)"

# ---- runtime ----
FROM ${PYTHON_IMAGE}
ARG UID=10001
RUN groupadd --gid ${UID} grasp \
 && useradd --uid ${UID} --gid grasp --home-dir /app --no-create-home --shell /usr/sbin/nologin grasp
COPY --from=build /opt/venv /opt/venv
COPY --chown=root:root models/manifest.json models/*.onnx /app/models/
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    GRASP_HOST=0.0.0.0 \
    GRASP_HTTP_PORT=8000 \
    GRASP_GRPC_PORT=50051 \
    GRASP_MODELS_DIR=/app/models
WORKDIR /app
USER ${UID}:${UID}
EXPOSE 8000 50051
# Ready only once the models are loaded and warm, and not while draining after SIGTERM.  With
# GRASP_TLS_CERT_FILE set it asks over HTTPS without verifying (loopback: the certificate names the
# service, not 127.0.0.1), as kubelet's probes do.
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
  CMD ["python3", "-c", "import os, ssl, urllib.request; tls = bool(os.environ.get('GRASP_TLS_CERT_FILE')); urllib.request.urlopen(('https' if tls else 'http') + '://127.0.0.1:' + os.environ.get('GRASP_HTTP_PORT', '8000') + '/v2/health/ready', timeout=2, context=ssl._create_unverified_context() if tls else None)"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["python3", "-m", "service"]

# syntax=docker/dockerfile:1
# the fusion service (static map, LiDAR obstacle layer, patch overlay).
# python:3.11-slim and the core dependencies only (no torch, no simulator). Build from the
# repository root (the compose file does):
#   docker build -f deploy/docker/fusion.Dockerfile -t navpatch/fusion .
# .dockerignore keeps the build context to the package sources: no secret, certificate, key or
# .env can reach a layer. The build stage installs into a virtual environment that is copied
# whole into the final stage: no wheel, pip cache or source tree stays in its layers.
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY navpatch navpatch
COPY shared shared
COPY services services
COPY sim sim
RUN python -m venv /opt/venv && /opt/venv/bin/pip install --no-cache-dir . \
 && find /opt/venv -name __pycache__ -prune -exec rm -rf {} +

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 --user-group navpatch
COPY --from=build /opt/venv /opt/venv
COPY deploy/docker/healthcheck.py /opt/navpatch/healthcheck.py
# numba's compiled ray clearing is cached in the compose file's tmpfs (the root is read-only): it
# is compiled once when the container starts, before the service reports ready
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    NUMBA_CACHE_DIR=/tmp/numba
USER navpatch
WORKDIR /home/navpatch
CMD ["python", "-m", "navpatch.services.fusion"]

# syntax=docker/dockerfile:1
# the VLM service (OpenAI-compatible client; the API key comes at run time from a secret file or the environment, never from the image).
# Slim: python:3.11-slim and the core dependencies only (no torch, no simulator). Build from the
# repository root:  docker build -f deploy/docker/vlm.Dockerfile -t navpatch/vlm .
# Only the package sources are copied in (no deploy/secrets, no deploy/certs, no .env): no secret
# can end up in a layer.
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY navpatch navpatch
COPY shared shared
COPY services services
COPY sim sim
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 navpatch
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels
USER navpatch
WORKDIR /home/navpatch
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "navpatch.services.vlm"]

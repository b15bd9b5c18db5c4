# syntax=docker/dockerfile:1
# The grounding service with its real backend (GroundingDINO + SAM 2.1 through transformers),
# the only image that carries torch, built for CUDA: the CUDA wheel of torch brings its own CUDA
# runtime, so the host needs only the NVIDIA driver and the container toolkit. torch is pinned
# (TORCH_VERSION from TORCH_INDEX) and the build fails if the installed torch has no CUDA build
# (torch.version.cuda; no GPU is needed to build). Model weights are not in the image: mount
# them at /models (see deploy/gpu_check.sh for the download commands). Build from the
# repository root:
#   docker build -f deploy/docker/grounding.Dockerfile -t navpatch/grounding .
# .dockerignore keeps the context to the package sources; the final stage copies the build
# stage's virtual environment whole (no wheel or pip cache in its layers).
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX=https://download.pytorch.org/whl/cu128
FROM python:3.11-slim AS build
ARG TORCH_VERSION
ARG TORCH_INDEX
WORKDIR /src
RUN python -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX}"
COPY pyproject.toml README.md ./
COPY navpatch navpatch
COPY shared shared
COPY services services
COPY sim sim
RUN echo "torch==${TORCH_VERSION}" > /tmp/torch.txt \
 && /opt/venv/bin/pip install --no-cache-dir -c /tmp/torch.txt ".[grounding]" \
 && /opt/venv/bin/python -c "import sys, torch; sys.exit(0 if torch.version.cuda else \
'torch ' + torch.__version__ + ' has no CUDA build: set TORCH_INDEX to a CUDA index')" \
 && find /opt/venv -name __pycache__ -prune -exec rm -rf {} +

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 --user-group navpatch
COPY --from=build /opt/venv /opt/venv
COPY deploy/docker/healthcheck.py /opt/navpatch/healthcheck.py
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 HF_HOME=/tmp/hf
USER navpatch
WORKDIR /home/navpatch
# several workers share the frames: each container is its own worker, named by its host name
CMD ["sh", "-c", "exec python -m navpatch.services.grounding --worker \"${NAVPATCH_WORKER:-$HOSTNAME}\""]

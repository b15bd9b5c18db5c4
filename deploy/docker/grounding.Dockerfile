# syntax=docker/dockerfile:1
# The grounding service with its real backend (GroundingDINO + SAM 2.1 through transformers),
# the only image that carries torch, built for CUDA: the CUDA wheel of torch brings its own CUDA
# runtime, so the host needs only the NVIDIA driver and the container toolkit (compose asks for
# one GPU per worker). Model weights are not in the image: mount them at /models (see
# deploy/gpu_check.sh for the download commands). Build from the repository root:
#   docker build -f deploy/docker/grounding.Dockerfile -t navpatch/grounding .
# Only the package sources are copied in: no secret can end up in a layer.
ARG TORCH_INDEX=https://download.pytorch.org/whl/cu128
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY navpatch navpatch
COPY shared shared
COPY services services
COPY sim sim
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim
ARG TORCH_INDEX
RUN useradd --create-home --uid 10001 navpatch
RUN pip install --no-cache-dir torch --index-url "${TORCH_INDEX}"
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir "$(ls /wheels/*.whl)[grounding]" && rm -rf /wheels
USER navpatch
WORKDIR /home/navpatch
ENV PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 HF_HOME=/tmp/hf
# several workers share the frames: each container is its own worker, named by its host name
CMD ["sh", "-c", "exec python -m navpatch.services.grounding --worker \"${NAVPATCH_WORKER:-$HOSTNAME}\""]

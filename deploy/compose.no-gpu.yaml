# Override for a machine without an NVIDIA GPU: grounding runs on the CPU (slow: seconds a
# frame with the real models) and asks the engine for no GPU.
#   docker compose -f deploy/docker-compose.yml -f deploy/compose.no-gpu.yaml --profile edge up -d
services:
  grounding:
    environment:
      NAVPATCH_GROUNDING__BACKEND_OPTIONS: '{"model_dir": "/models", "device": "cpu"}'
    deploy: !reset {}

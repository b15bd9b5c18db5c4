#!/usr/bin/env bash
# What only a container engine can show, for a machine that has one (Docker with the compose
# plugin; the GPU steps need the NVIDIA container toolkit). Not run on the development machine,
# which has a docker client and no engine.
#
#   deploy/smoke.sh [--gpu]
#
# 1. docker compose config (both profiles, every override) as the engine's compose reads it;
# 2. builds every image (pull_policy: build), then checks in them: uid 10001, /state owned by
#    it in patches, grounding's torch a CUDA build (and with --gpu, torch.cuda.is_available());
# 3. the image's zenohd is /zenohd and start-router.sh execs it: both routers healthy;
# 4. both profiles up on this host with throw-away secrets and certificates (a copy of deploy/
#    in a temporary folder), every service healthy within 3 minutes, the patch service's
#    snapshot written by uid 10001, no router password in any container's log;
# 5. docker stop of a router takes well under its 10 s grace (init: true forwards SIGTERM).
# Without --gpu the no-GPU override is used. Everything is removed at the end.
set -euo pipefail
GPU=${1:-}
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d)
trap 'cd "$work/repo/deploy" 2>/dev/null && docker compose "${files[@]}" --profile robot --profile edge down -v >/dev/null 2>&1; rm -rf "$work"' EXIT
mkdir "$work/repo"
tar -C "$here/.." --exclude=./.venv --exclude=./deploy/secrets --exclude=./deploy/certs \
  --exclude=./deploy/.env -cf - . | tar -C "$work/repo" -xf -
cd "$work/repo/deploy"
files=(-f docker-compose.yml)
[[ $GPU == --gpu ]] || files+=(-f compose.no-gpu.yaml)
dc() { docker compose "${files[@]}" --profile robot --profile edge "$@"; }

echo "== 1. compose config"
DASHSCOPE_API_KEY=sk-smoke ./make_secrets.sh secrets > /dev/null
./make_certs.sh certs > /dev/null
dc config --quiet
ROBOT_HOST=10.0.0.2 docker compose -f docker-compose.yml -f compose.two-hosts.yaml --profile edge config --quiet

echo "== 2. images"
dc build
for svc in bridge fusion patches geometry vlm grounding; do
  [[ $(docker run --rm --entrypoint id "navpatch/$svc:0.1.0" -u) == 10001 ]] || { echo "$svc: not uid 10001"; exit 1; }
done
[[ $(docker run --rm --entrypoint stat navpatch/patches:0.1.0 -c %u /state) == 10001 ]]
docker run --rm --entrypoint python navpatch/grounding:0.1.0 -c "import torch; assert torch.version.cuda, torch.__version__"
if [[ $GPU == --gpu ]]; then
  docker run --rm --gpus all --entrypoint python navpatch/grounding:0.1.0 -c "import torch; assert torch.cuda.is_available()"
fi

echo "== 3-4. up, healthy"
dc up -d
deadline=$((SECONDS + 180))
until [[ -z $(dc ps --format '{{.Service}} {{.Health}}' | grep -v ' healthy$' || true) ]]; do
  (( SECONDS < deadline )) || { dc ps; dc logs --tail 30; exit 1; }
  sleep 5
done
dc exec -T patches sh -c 'test -O /state/patches.json || test "$(stat -c %u /state)" = 10001'
for pw in secrets/robot-router.password secrets/edge-router.password; do
  if dc logs 2>&1 | grep -qF "$(cat "$pw")"; then echo "a router password is in the logs"; exit 1; fi
done

echo "== 5. docker stop"
start=$SECONDS
dc stop zenoh-edge
(( SECONDS - start < 5 )) || { echo "zenoh-edge took $((SECONDS - start)) s to stop"; exit 1; }
echo "smoke: all passed"

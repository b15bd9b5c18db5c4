"""Container healthcheck of a NavPatch service: is its own liveliness token seen by its router?

Runs inside the service's container (``python /opt/navpatch/healthcheck.py``) with the
service's environment: it opens a client session to the same router as the same Zenoh user
(password from the same secret file, never printed), asks for
``navpatch/<robot>/alive/<user>/<worker>`` (the worker: the host name for grounding, whose
replicas are named by it; any otherwise) and exits 0 when a token answers, 1 when none does,
2 when the session cannot open. Plain zenoh and the standard library only.
"""

from __future__ import annotations

import json
import os
import sys


def main() -> int:
    import zenoh

    env = os.environ
    user = env["NAVPATCH_ZENOH__USER"]
    worker = env.get("HOSTNAME", "*") if user == "grounding" else "*"
    key = f"navpatch/{env.get('NAVPATCH_ROBOT_ID', 'robot0')}/alive/{user}/{worker}"
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", env["NAVPATCH_ZENOH__CONNECT"])
    with open(env["NAVPATCH_ZENOH__PASSWORD_FILE"], encoding="utf-8") as f:
        password = f.read().strip()
    cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as err:
        print(f"unhealthy: no session with the router: {err}", file=sys.stderr)
        return 2
    try:
        alive = [r for r in session.liveliness().get(key, timeout=5.0) if r.ok is not None]
    finally:
        session.close()
    if not alive:
        print(f"unhealthy: no liveliness token on {key}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The bus over Eclipse Zenoh (zenoh-python has no asyncio API; this module is the adapter).

* Subscriber callbacks run on Zenoh's threads; each hands its payload into the event loop with
  ``loop.call_soon_threadsafe``, where the subscription's drop-oldest ``Inbox`` takes it and the
  handler runs (``Subscription.run_ready``) in the same loop callback. Payloads that arrive
  while a hand-over is already on its way ride along with it: one wake-up of the loop for a
  burst, and a latest-only inbox still keeps only the newest of it.
* Publishers use BLOCK congestion control when ``block_on_congestion`` (maps, patch events: must
  arrive) and DROP otherwise (high-rate sensor streams, where the newest sample is what matters).
* The session is always closed (``close``), or the process hangs at exit.
* Never fork after opening: services are started as fresh interpreters (see ``launcher``).
* Credentials: a service names its Zenoh user; the password is read from a file (a Docker
  secret) or an environment variable when the session opens, so it is never a settings value,
  never in the effective configuration that services log, and never in a message.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
from collections import deque
from pathlib import Path

import zenoh
from pydantic import BaseModel, Field

from . import trace
from .bus import Bus, Publisher, Subscription

log = logging.getLogger(__name__)


class ZenohSettings(BaseModel):
    """How a service joins the Zenoh network (defaults: a client of a router on loopback)."""

    model_config = {"extra": "forbid"}

    mode: str = Field("client", pattern="^(peer|client|router)$")
    connect: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    user: str | None = Field(
        None, description="Zenoh user name (usrpwd authentication); None: no credentials"
    )
    password_file: str | None = Field(
        None, description="file holding the user's password (a Docker secret); wins over env"
    )
    password_env: str = Field(
        "NAVPATCH_ZENOH_PASSWORD", description="environment variable holding the password"
    )
    tls_root_ca: str | None = Field(None, description="CA certificate for tls/ endpoints")
    tls_cert: str | None = Field(None, description="own certificate for mutual TLS")
    tls_key: str | None = Field(None, description="own private key for mutual TLS")

    def password(self) -> str:
        """The user's password from ``password_file`` or ``$password_env`` (never logged)."""
        if self.password_file:
            try:
                value = Path(self.password_file).read_text(encoding="utf-8").strip()
            except OSError as err:
                detail = f"cannot read zenoh password_file {self.password_file}: {err}"
                raise ValueError(detail) from None
            if not value:
                raise ValueError(f"zenoh password_file {self.password_file} is empty")
            return value
        value = os.environ.get(self.password_env, "").strip()
        if not value:
            raise ValueError(
                f"zenoh user {self.user!r} has no password: "
                f"set password_file or ${self.password_env}"
            )
        return value

    def to_zenoh(self) -> zenoh.Config:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen or self.mode == "router":
            cfg.insert_json5("listen/endpoints", json.dumps(self.listen))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.user is not None:
            auth = {"user": self.user, "password": self.password()}
            cfg.insert_json5("transport/auth/usrpwd", json.dumps(auth))
        tls = {
            "root_ca_certificate": self.tls_root_ca,
            "connect_certificate": self.tls_cert,
            "connect_private_key": self.tls_key,
        }
        tls = {k: v for k, v in tls.items() if v}
        if self.tls_cert and self.tls_key:
            tls["enable_mtls"] = True
        if tls:
            cfg.insert_json5("transport/link/tls", json.dumps(tls))
        return cfg


class _ZenohPublisher(Publisher):
    def __init__(self, pub: zenoh.Publisher, key: str):
        self._pub = pub
        self.key = key

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)


class ZenohBus(Bus):
    """A bus on one Zenoh session, bound to the running event loop."""

    realtime = True
    pumped = False

    def __init__(self, settings: ZenohSettings | None = None, session: zenoh.Session | None = None):
        super().__init__()
        self.settings = settings or ZenohSettings()
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(self.settings.to_zenoh())
        self._loop = asyncio.get_running_loop()
        self._entities: list = []
        self._publishers: dict[tuple[str, bool], _ZenohPublisher] = {}

    def publisher(self, key: str, *, block_on_congestion: bool = False) -> Publisher:
        found = self._publishers.get((key, block_on_congestion))
        if found is None:
            cc = (
                zenoh.CongestionControl.BLOCK
                if block_on_congestion
                else zenoh.CongestionControl.DROP
            )
            pub = self.session.declare_publisher(key, congestion_control=cc)
            self._entities.append(pub)
            found = self._publishers[(key, block_on_congestion)] = _ZenohPublisher(pub, key)
        return found

    def _attach(self, sub: Subscription) -> None:
        loop, offer, run_ready = self._loop, sub.offer, sub.run_ready
        arrived: deque[tuple[str, bytes]] = deque()  # appended on Zenoh's threads
        verbatim = sub.key if "*" not in sub.key else None  # the only key it can receive
        handing_over = False

        def hand_over() -> None:  # in the loop
            nonlocal handing_over
            handing_over = False  # first: a payload arriving from now on calls again
            while arrived:
                offer(arrived.popleft())
            run_ready()

        tracing = trace.ENABLED  # ``bench latency``'s steps (``shared.trace``); off: one branch

        def on_sample(sample: zenoh.Sample) -> None:
            nonlocal handing_over
            payload = sample.payload.to_bytes()
            if tracing:
                trace.arrived(payload)
            arrived.append((verbatim or str(sample.key_expr), payload))
            if not handing_over:
                handing_over = True
                try:
                    loop.call_soon_threadsafe(hand_over)
                except RuntimeError:  # loop already closed during shutdown
                    arrived.clear()
                    handing_over = False

        self._entities.append(self.session.declare_subscriber(sub.key, on_sample))

    def declare_token(self, key: str) -> object:
        token = self.session.liveliness().declare_token(key)
        self._entities.append(token)
        return token

    def watch_liveliness(self, key: str, on_change) -> None:
        """Call ``on_change(key, alive)`` in the loop for tokens appearing or disappearing."""
        loop = self._loop

        def on_sample(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(on_change, str(sample.key_expr), alive)

        self._entities.append(
            self.session.liveliness().declare_subscriber(key, on_sample, history=True)
        )

    async def close(self) -> None:
        await super().close()
        for ent in reversed(self._entities):
            with contextlib.suppress(Exception):  # already undeclared by a closing session
                ent.undeclare()
        self._entities.clear()
        if self._own_session and not self.session.is_closed():
            self.session.close()

"""The deployment's Zenoh router configurations (``deploy/zenoh/*.json5``), outside Docker.

The JSON5 files are written for the ``eclipse/zenoh`` containers: secrets under
``/run/secrets/``, certificates under ``/etc/zenoh/certs/``, the router's own password as the
placeholder ``@ZENOH_PASSWORD@``. ``router_config`` loads one of them through Zenoh's own parser
(so an unknown key is an error here as it is in zenohd), points those paths at local folders,
puts the password in from a file, and optionally replaces the endpoints, so that
``navpatch up --profile robot|edge`` and the tests run the same router configuration in a
Python process. ``access_rules`` reads the access control back as plain data, for checks.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import zenoh

SECRETS_PREFIX = "/run/secrets/"
CERTS_PREFIX = "/etc/zenoh/certs/"
PASSWORD_PLACEHOLDER = "@ZENOH_PASSWORD@"
PATH_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
)
PROFILE_DICTIONARY = {"robot": "zenoh_users_robot.txt", "edge": "zenoh_users_edge.txt"}
"""Which dictionary file of ``make_secrets.sh`` a profile's router checks credentials against."""


def get(cfg: zenoh.Config, key: str):
    """A configuration value as plain data (None when unset)."""
    return json.loads(cfg.get_json(key))


@dataclass(frozen=True)
class Localisation:
    """Where the container paths of a router configuration live on this machine."""

    secrets_dir: Path | None = None
    certs_dir: Path | None = None
    dictionary: str | None = None  # file name in secrets_dir that replaces /run/secrets/zenoh_users

    def path(self, value: str) -> str:
        if self.secrets_dir is not None and value.startswith(SECRETS_PREFIX):
            name = value[len(SECRETS_PREFIX) :]
            if name == "zenoh_users" and self.dictionary:
                name = self.dictionary
            return str(self.secrets_dir / name)
        if self.certs_dir is not None and value.startswith(CERTS_PREFIX):
            return str(self.certs_dir / value[len(CERTS_PREFIX) :])
        return value


def router_config(
    path: str | Path,
    *,
    local: Localisation | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
) -> zenoh.Config:
    """The router configuration at ``path``, localised; endpoints replaced when given.

    The router's password (for its usrpwd ``user``) is read from ``<secrets_dir>/<user>.password``
    when the file holds the placeholder; it is never logged.
    """
    cfg = zenoh.Config.from_file(str(path))
    local = local or Localisation()
    for key in PATH_KEYS:
        value = get(cfg, key)
        if isinstance(value, str):
            cfg.insert_json5(key, json.dumps(local.path(value)))
    user = get(cfg, "transport/auth/usrpwd/user")
    if get(cfg, "transport/auth/usrpwd/password") == PASSWORD_PLACEHOLDER:
        if local.secrets_dir is None:
            raise ValueError(f"{path}: router user {user!r} needs a secrets folder")
        secret = local.secrets_dir / f"{user}.password"
        try:
            password = secret.read_text(encoding="utf-8").strip()
        except OSError as err:
            raise ValueError(f"cannot read the router password {secret}: {err}") from None
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
    return cfg


def access_rules(cfg: zenoh.Config) -> dict[str, list[dict]]:
    """Per subject id, the rules that apply to it (``{"permission", "flows", "messages",
    "key_exprs", "id"}``), from the configuration's access-control policies."""
    acl = get(cfg, "access_control") or {}
    rules = {r["id"]: r for r in acl.get("rules") or []}
    out: dict[str, list[dict]] = {s["id"]: [] for s in acl.get("subjects") or []}
    for policy in acl.get("policies") or []:
        for subject in policy["subjects"]:
            out.setdefault(subject, []).extend(rules[r] for r in policy["rules"])
    return out


def subjects(cfg: zenoh.Config) -> dict[str, dict]:
    """The access-control subjects by id."""
    acl = get(cfg, "access_control") or {}
    return {s["id"]: s for s in acl.get("subjects") or []}

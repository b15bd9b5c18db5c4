"""Secrets stay secrets: a Zenoh password comes from a file or the environment when the session
opens, never from the settings, so it is in no effective configuration, log line or error."""

import json

import pytest

from navpatch.router import Localisation, router_config
from navpatch.settings import effective_config, load_settings
from navpatch.shared.zenoh_bus import ZenohSettings

SECRET = "s3cr3t-value-0123456789"


def test_password_from_file_or_environment_never_in_the_configuration(tmp_path, monkeypatch):
    pw = tmp_path / "fusion.password"
    pw.write_text(SECRET + "\n")
    monkeypatch.setenv("NAVPATCH_ZENOH__USER", "fusion")
    monkeypatch.setenv("NAVPATCH_ZENOH__PASSWORD_FILE", str(pw))
    s = load_settings()
    assert s.zenoh.password() == SECRET
    assert SECRET not in effective_config(s)  # what every service logs at start
    cfg = s.zenoh.to_zenoh()
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "fusion"
    monkeypatch.delenv("NAVPATCH_ZENOH__PASSWORD_FILE")
    monkeypatch.setenv("NAVPATCH_ZENOH_PASSWORD", SECRET)  # not a settings field: no prefix clash
    s = load_settings()
    assert s.zenoh.password() == SECRET and SECRET not in effective_config(s)


def test_missing_or_empty_password_names_its_source_not_a_value(tmp_path, monkeypatch):
    monkeypatch.delenv("NAVPATCH_ZENOH_PASSWORD", raising=False)
    with pytest.raises(ValueError, match="NAVPATCH_ZENOH_PASSWORD"):
        ZenohSettings(user="fusion").to_zenoh()
    empty = tmp_path / "empty"
    empty.write_text("\n")
    with pytest.raises(ValueError, match="is empty"):
        ZenohSettings(user="fusion", password_file=str(empty)).to_zenoh()
    assert ZenohSettings().to_zenoh().get_json("transport/auth/usrpwd/user") == "null"


def test_router_configuration_takes_its_password_from_the_secrets_folder(tmp_path):
    (tmp_path / "robot-router.password").write_text(SECRET)
    local = Localisation(tmp_path, tmp_path / "certs", "zenoh_users_robot.txt")
    from deploy_helpers import DEPLOY

    cfg = router_config(DEPLOY / "zenoh" / "robot.json5", local=local)
    assert json.loads(cfg.get_json("transport/auth/usrpwd/password")) == SECRET
    assert json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) == str(
        tmp_path / "zenoh_users_robot.txt"
    )
    assert json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) == str(
        tmp_path / "certs" / "ca.pem"
    )
    with pytest.raises(ValueError, match="secrets folder"):
        router_config(DEPLOY / "zenoh" / "robot.json5")

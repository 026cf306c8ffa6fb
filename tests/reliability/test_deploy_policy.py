"""The exposure policy over every Zenoh file in deploy/zenoh (whatever files are added later):
each parses with zenoh.Config.from_file; multicast scouting is off; plain TCP listens on loopback
only; anything listening beyond loopback is mutual TLS with access control that denies by default
and explicitly denies remote puts of velocity and PTU commands. (The files' behaviour on real
sessions, the ACL included: tests/ops/test_deploy.py.)"""
import json
from pathlib import Path

import pytest
import zenoh

from shared.keys import keys

DEPLOY_ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
FILES = sorted(DEPLOY_ZENOH.glob("*.json5"))


def _get(conf: zenoh.Config, key: str):
    raw = conf.get_json(key)
    return json.loads(raw) if raw not in (None, "") else None


def _endpoints(value) -> list[str]:
    if value is None:
        return []
    return list(value) if isinstance(value, list) else [e for v in dict(value).values() for e in v]


def test_there_are_zenoh_files():
    assert FILES, f"no Zenoh configuration in {DEPLOY_ZENOH}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_exposure_policy(path):
    conf = zenoh.Config.from_file(str(path))
    assert _get(conf, "scouting/multicast/enabled") is False
    listen = _endpoints(_get(conf, "listen/endpoints"))
    exposed = []
    for endpoint in listen:
        proto, _, address = endpoint.partition("/")
        host = address.rsplit(":", 1)[0].strip("[]")
        if host in ("127.0.0.1", "::1", "localhost"):
            continue
        assert proto == "tls", f"{path.name}: {endpoint} listens beyond loopback without TLS"
        exposed.append(endpoint)
    if not exposed:
        return
    assert _get(conf, "transport/link/tls/enable_mtls") is True, f"{path.name}: TLS without client certificates"
    assert _get(conf, "access_control/enabled") is True and _get(conf, "access_control/default_permission") == "deny"
    rules = _get(conf, "access_control/rules")
    k = keys("r")
    commands = {k.cmd_vel.replace("/r/", "/*/"), k.ptu_cmd.replace("/r/", "/*/")}
    denied = set()
    for rule in rules:
        if rule["permission"] == "deny" and "ingress" in rule["flows"] and "put" in rule["messages"]:
            denied |= set(rule["key_exprs"])
    assert commands <= denied, f"{path.name}: remote puts of {sorted(commands - denied)} are not denied explicitly"

"""Zenoh mutual TLS for the fleet: a CA, one certificate per identity, and per-identity Zenoh configs whose
``access_control`` lets each peer certificate publish only what :class:`mesh.security.TrustStore` allows.

``comap-gcs keys init`` writes, next to the signing keys (docs/security.md)::

    tls/ca.pem  tls/ca-key.pem (0600)             the fleet's TLS CA (ECDSA P-256)
    tls/<name>.pem  tls/<name>-key.pem (0600)     each identity's certificate, common name = identity name
    zenoh/<name>.json5                            a peer config: mTLS with that certificate, and the ACL

The ACL (Zenoh ``access_control``, subjects by ``cert_common_names``) is checked by every peer on what
it receives: everyone of the fleet may declare subscribers, queryables and queries under the fleet's
prefix; each identity may ``put`` only on its keys (a vehicle under ``vehicle/<id>/`` and ``auction/``,
the ground station under ``gcs/``, a sensor source on its vehicle's ``detections``), reply only there,
and declare only its own liveliness token. A session without a certificate of the fleet's CA does not
get a link at all. Endpoints are ``tls/HOST:PORT``; certificates name ``localhost`` and ``127.0.0.1``
plus the hosts given (``hosts``), since Zenoh checks the server's name on connect.

A session has one certificate, so a process that is the sensor source of several vehicles (the mock's
world) joins with the certificate ``sensors`` (:data:`SENSORS_CN`), allowed to put on every vehicle's
``detections`` key; each detection is still signed with its vehicle's ``sensor:<id>`` identity, which
the receiver checks.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from common import keys
from mesh.security import TrustStore

__all__ = ["SENSORS_CN", "acl_for", "init_tls", "tls_file", "zenoh_config_file"]

SENSORS_CN = "sensors"

VALID_DAYS = 365


def tls_file(name: str) -> str:
    """The stem of an identity's certificate files (``sensor:U1`` -> ``sensor-U1``)."""
    return name.replace(":", "-")


def zenoh_config_file(keys_dir: str | os.PathLike[str], name: str) -> Path:
    return Path(keys_dir) / "zenoh" / f"{tls_file(name)}.json5"


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _ca(tls: Path, now: datetime.datetime,
        renew: bool) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    if not renew and (tls / "ca.pem").exists() and (tls / "ca-key.pem").exists():
        cert = x509.load_pem_x509_certificate((tls / "ca.pem").read_bytes())
        key = serialization.load_pem_private_key((tls / "ca-key.pem").read_bytes(), None)
        assert isinstance(key, ec.EllipticCurvePrivateKey)
        return cert, key
    key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name("comap-fleet-ca")
    cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    (tls / "ca.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(tls / "ca-key.pem", key)
    return cert, key


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in ["localhost", "127.0.0.1", *hosts]:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def acl_for(trust: TrustStore) -> dict[str, Any]:
    """The Zenoh ``access_control`` section of the fleet (see the module docstring)."""
    fleet_all = keys.everything(trust.fleet)
    members = sorted(trust.members) + [SENSORS_CN]
    rules: list[dict[str, Any]] = [
        {"id": "fleet", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": ["declare_subscriber", "declare_queryable", "query", "declare_liveliness_subscriber",
                      "liveliness_query"], "key_exprs": [fleet_all]},
        {"id": "to-fleet", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "reply", "liveliness_token"], "key_exprs": [fleet_all]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "fleet", "cert_common_names": members}]
    policies: list[dict[str, Any]] = [{"rules": ["fleet", "to-fleet"], "subjects": ["fleet"]}]
    for name in members:
        m = trust.members.get(name)
        sid = f"id-{tls_file(name)}"
        exprs = trust.allowed(name) if m is not None else [
            keys.vehicle_detections(trust.fleet, v) for v in sorted(trust.vehicles)]
        if m is not None and m.role == "vehicle":
            own = f"{keys.fleet_prefix(trust.fleet)}/vehicle/{m.vehicle}/**"
            exprs = [own, keys.all_auctions(trust.fleet)]
        rules.append({"id": f"pub-{tls_file(name)}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put", "delete", "reply"], "key_exprs": exprs})
        if m is not None and m.role == "vehicle" and m.vehicle:
            rules.append({"id": f"live-{tls_file(name)}", "permission": "allow", "flows": ["ingress"],
                          "messages": ["liveliness_token"],
                          "key_exprs": [keys.liveliness(trust.fleet, m.vehicle)]})
        subjects.append({"id": sid, "cert_common_names": [name]})
        policies.append({"rules": [r["id"] for r in rules if r["id"].endswith(f"-{tls_file(name)}")],
                         "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def init_tls(keys_dir: str | os.PathLike[str], trust: TrustStore, names: Sequence[str] | None = None,
             hosts: Sequence[str] = (), new_ca: bool = True) -> None:
    """Write the CA (a new one unless ``new_ca`` is False and one exists), the certificates of ``names``
    (default: every member) and every member's Zenoh config (the ACL follows ``trust``)."""
    d = Path(keys_dir)
    tls = d / "tls"
    tls.mkdir(parents=True, exist_ok=True)
    (d / "zenoh").mkdir(exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    ca, ca_key = _ca(tls, now, new_ca)
    for name in ([*sorted(trust.members), SENSORS_CN] if names is None else names):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(ca.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
                .add_extension(_san(hosts), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .sign(ca_key, hashes.SHA256()))
        (tls / f"{tls_file(name)}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_key(tls / f"{tls_file(name)}-key.pem", key)
    acl = acl_for(trust)
    for name in [*trust.members, SENSORS_CN]:
        stem = str((tls / tls_file(name)).resolve())
        cfg = {
            "mode": "peer",
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {
                "root_ca_certificate": str((tls / "ca.pem").resolve()),
                "listen_private_key": f"{stem}-key.pem", "listen_certificate": f"{stem}.pem",
                "connect_private_key": f"{stem}-key.pem", "connect_certificate": f"{stem}.pem",
                "enable_mtls": True}}},
            "access_control": acl,
        }
        header = (f"// comap: Zenoh peer config of {name}, fleet {trust.fleet} (comap-gcs keys init).\n"
                  "// mTLS with its certificate; the ACL: each fleet certificate publishes its keys only.\n")
        zenoh_config_file(d, name).write_text(header + json.dumps(cfg, indent=1) + "\n")

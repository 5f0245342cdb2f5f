"""Certificates for a deployment's TLS links (deploy/secure_two_hosts.yaml): one CA, and for each host a
certificate whose common name is the host's name (what the robot router's access control matches) and
whose subject alternative name is the address the other hosts dial (Zenoh checks it on connect).

``chorus certs OUT --host robot=192.168.1.20 --host workstation=192.168.1.10`` writes ``ca.pem`` (and
``ca.key``: keep it off the robot) and ``<host>.pem`` / ``<host>.key`` for each; copy the CA certificate
and a host's own pair to that host (the manifest reads them from /etc/chorus/tls/)."""

from __future__ import annotations

import datetime as dt
import ipaddress
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALIDITY_DAYS = 3650
CA_NAME = "ca"


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _write(directory: Path, stem: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> None:
    (directory / f"{stem}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path = directory / f"{stem}.key"
    key_path.touch(mode=0o600)
    key_path.chmod(0o600)
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))


def _san(address: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(address))
    except ValueError:
        return x509.DNSName(address)


def make_deployment_certs(directory: Path, hosts: dict[str, str], ca_common_name: str = "chorus-ca") -> list[Path]:
    """A fresh CA and a certificate for each ``host name -> address`` in ``directory``; the paths written."""
    if not hosts:
        raise ValueError("name at least one host (NAME=ADDRESS)")
    reserved = sorted(set(hosts) & {CA_NAME})
    if reserved:
        raise ValueError(f"a host may not be called {reserved[0]!r}: that file is the CA's")
    directory.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(_name(ca_common_name)).issuer_name(_name(ca_common_name))
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALIDITY_DAYS))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=False, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    _write(directory, CA_NAME, ca, ca_key)
    written = [directory / f"{CA_NAME}.pem"]
    for host, address in hosts.items():
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(host)).issuer_name(ca.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALIDITY_DAYS))
                .add_extension(x509.SubjectAlternativeName([_san(address)]), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                # Both ends of a router-to-router link authenticate (mutual TLS): server and client use.
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write(directory, host, cert, key)
        written.append(directory / f"{host}.pem")
    return written

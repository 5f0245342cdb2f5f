"""A self-signed TLS certificate for the headset page (WebXR only runs in a secure context).

Browsers expose WebXR only to pages served over HTTPS (or from localhost), so the workstation serves the
headset page with a certificate of its own. ``make_certificate`` writes one, valid for ``localhost``,
``127.0.0.1`` and the hosts you name (the workstation's LAN address, its host name).

Trusting it on a Meta Quest
---------------------------
1. Make the certificate for the address the Quest will use, e.g. ``make_certificate(Path("certs"),
   ["192.168.1.20"])`` (``lan_addresses()`` lists this machine's candidates), and start the teleop service
   with the headset device (it listens on 0.0.0.0:8443 by default).
2. Put the Quest on the same network; in its Browser open ``https://192.168.1.20:8443``.
3. The browser warns that the connection is not private: choose *Advanced* → *Proceed to 192.168.1.20
   (unsafe)*. The Quest Browser remembers the exception for this certificate; the page, and its websocket
   to the same origin, now work. Do it again whenever you make a new certificate.
4. Alternatively install the certificate as a CA (it is its own CA): copy ``cert.pem`` to the headset
   (``adb push certs/cert.pem /sdcard/Download/``), then in the Quest's Android settings (Settings →
   Security → Encryption & credentials → Install a certificate → CA certificate) pick it. No warning then.
5. Press *Enter VR* on the page; the overlay says ``connected`` when the socket to the workstation is up.

The private key is written with mode 0600; keep it on the workstation.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CERT_NAME = "cert.pem"
KEY_NAME = "key.pem"
# Apple caps server certificates at 825 days; staying under it keeps the certificate usable everywhere.
VALIDITY_DAYS = 825


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def make_certificate(directory: Path, hosts: list[str]) -> tuple[Path, Path]:
    """Write a fresh self-signed certificate and its key into ``directory``; return (cert, key) paths.

    Subject alternative names: ``localhost``, ``127.0.0.1`` and every entry of ``hosts`` (IP addresses
    become IP SANs, anything else a DNS SAN)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(["localhost", "127.0.0.1", *hosts]))  # ordered, without duplicates
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "Chorus headset " + names[-1]),
                         x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Chorus teleop")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))  # tolerate a headset clock slightly behind
        .not_valid_after(now + dt.timedelta(days=VALIDITY_DAYS))
        .add_extension(x509.SubjectAlternativeName([_san(n) for n in names]), critical=False)
        # CA so that it can be installed as a trust anchor on the headset (step 4 above).
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, content_commitment=False,
                                     key_encipherment=False, data_encipherment=False, key_agreement=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    cert_path, key_path = directory / CERT_NAME, directory / KEY_NAME
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.touch(mode=0o600)
    key_path.chmod(0o600)
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return cert_path, key_path


def lan_addresses() -> list[str]:
    """This machine's likely LAN addresses (IPv4), for the certificate's SANs and the URL to open."""
    found: list[str] = []
    try:  # the address of the interface that routes outward; a UDP connect sends nothing
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))
            found.append(s.getsockname()[0])
    except OSError:
        pass
    try:
        found += socket.gethostbyname_ex(socket.gethostname())[2]
    except OSError:
        pass
    return [a for a in dict.fromkeys(found) if not a.startswith("127.")]

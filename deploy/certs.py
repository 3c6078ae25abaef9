"""`snake deploy certs`: a robot CA and one certificate per host, for Zenoh over mutual TLS.

Layout of the certificate directory (``<dir>/``):

- ``ca.pem``, ``ca.key`` - the robot's CA (the key never leaves the operator's machine).
- ``<host>.pem``, ``<host>.key`` - one per inventory host and one for the operator
  (``operator``), signed by the CA. The common name is ``<robot>-<host>``: Zenoh's
  access control matches subjects by it (``cert_common_names``), so a certificate
  says which host a connection comes from and the router's rules say what that
  host may publish. Subject alternative names: the host's address and name (and
  127.0.0.1 and localhost for the head, whose own processes reach its router over
  loopback), so connecting sides can verify the name they dialled.

Keys are ECDSA P-256; certificates are valid for ``days`` (default 825). Existing
files are kept unless ``force``: re-running adds certificates for new hosts
only, so the CA of a deployed robot is not replaced by accident.
"""
from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

OPERATOR = "operator"
DEFAULT_DAYS = 825


@dataclass(frozen=True)
class Identity:
    """What one certificate is for: file stem, common name, names it may be dialled by."""

    stem: str
    common_name: str
    addresses: tuple[str, ...] = ()
    dns_names: tuple[str, ...] = ()


def common_name(robot: str, host: str) -> str:
    return f"{robot}-{host}"


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)  # tolerate small clock skew


def make_ca(robot: str, days: int = DEFAULT_DAYS) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = _key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{robot} robot CA"),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"snake robot {robot}")])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(_now())
            .not_valid_after(_now() + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def make_leaf(ident: Identity, ca_key, ca_cert: x509.Certificate, days: int = DEFAULT_DAYS):
    """A key and a certificate usable both as TLS server and client (routers listen, peers dial)."""
    key = _key()
    sans: list[x509.GeneralName] = [x509.DNSName(n) for n in ident.dns_names]
    sans += [x509.IPAddress(ipaddress.ip_address(a)) for a in ident.addresses]
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ident.common_name)]))
               .issuer_name(ca_cert.subject).public_key(key.public_key())
               .serial_number(x509.random_serial_number()).not_valid_before(_now())
               .not_valid_after(_now() + dt.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                            content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=True, encipher_only=False,
                                            decipher_only=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                     ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                              critical=False))
    if sans:
        builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
    return key, builder.sign(ca_key, hashes.SHA256())


def _load_ca(directory: Path):
    key = serialization.load_pem_private_key((directory / "ca.key").read_bytes(), password=None)
    cert = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
    return key, cert


def ensure(directory: Path, robot: str, identities: list[Identity], days: int = DEFAULT_DAYS,
           force: bool = False) -> list[str]:
    """Create the CA (if absent) and each identity's key and certificate (if absent); names written."""
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    written = []
    if force or not (directory / "ca.pem").exists():
        ca_key, ca_cert = make_ca(robot, days)
        _write_key(directory / "ca.key", ca_key)
        _write_cert(directory / "ca.pem", ca_cert)
        written.append("ca.pem")
        force = True  # a new CA invalidates every certificate signed by the old one
    else:
        ca_key, ca_cert = _load_ca(directory)
    for ident in identities:
        cert_path, key_path = directory / f"{ident.stem}.pem", directory / f"{ident.stem}.key"
        if not force and cert_path.exists() and key_path.exists() and _matches(cert_path, ident, ca_cert):
            continue
        key, cert = make_leaf(ident, ca_key, ca_cert, days)
        _write_key(key_path, key)
        _write_cert(cert_path, cert)
        written.append(cert_path.name)
    return written


def _matches(path: Path, ident: Identity, ca_cert: x509.Certificate) -> bool:
    """The certificate on disk is this identity's, from this CA, with the same names."""
    cert = x509.load_pem_x509_certificate(path.read_bytes())
    if cert.issuer != ca_cert.subject:
        return False
    cns = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not cns or cns[0].value != ident.common_name:
        return False
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return not ident.addresses and not ident.dns_names
    have_ips = {str(a) for a in san.get_values_for_type(x509.IPAddress)}
    return have_ips == {str(ipaddress.ip_address(a)) for a in ident.addresses} and \
        set(san.get_values_for_type(x509.DNSName)) == set(ident.dns_names)


def certificate_common_name(path: Path) -> str:
    cert = x509.load_pem_x509_certificate(Path(path).read_bytes())
    value = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    return value.decode() if isinstance(value, bytes) else value

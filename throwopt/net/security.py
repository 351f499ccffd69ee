"""Mutual TLS and access control for the Zenoh network: a project CA, one certificate per role,
and the Zenoh configuration file of each role.

:func:`init_security_dir` (``throwopt security init DIR``) writes into ``DIR``:

* ``ca.pem`` / ``ca.key``: a self-signed certificate authority (ECDSA P-256). The CA key signs
  new certificates only; no program reads it (keep it off the robot's machines).
* ``<role>.pem`` / ``<role>.key`` for each of :data:`ROLES`: a certificate signed by the CA whose
  common name is the role (the subject the access-control rules name), usable to listen and to
  connect (mutual TLS), and its key. Keys are written ``0600``, ``DIR`` itself ``0700``.
* ``<role>.json5``: the shipped template ``throwopt/data/zenoh/<role>.json5`` with ``DIR``'s
  absolute path filled in: the ``--config`` file of that role's programs.

The templates (:func:`template_text`) are Zenoh 1.x configuration files: peer mode, multicast
scouting off, ``tls/`` endpoints only, ``transport/link/tls`` with ``enable_mtls`` and the
project CA as the only root, and an ``access_control`` block with ``default_permission:
"deny"`` whose subjects are matched by certificate common name (``cert_common_names``). Each
role's file filters what that process sends and accepts:

=========  ==========================================================================
role       allowed (everything else is denied)
=========  ==========================================================================
planner    plan queries from ``teleop`` in, its queryable and replies out to ``teleop``
teleop     plan queries out to ``planner`` and its queryable and replies in; mocap
           puts in from ``bridge`` only; telemetry and status out to ``monitor`` only
bridge     mocap puts out to ``teleop`` and ``monitor``
monitor    telemetry and status in from ``teleop``, mocap in from ``bridge``
=========  ==========================================================================

A peer without a certificate, or with one from another CA, fails the TLS handshake; a peer
with a valid certificate of the wrong role connects but gets nothing through the rules.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import logging
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

from throwopt.errors import ConfigError

__all__ = [
    "ROLES",
    "SecurityFiles",
    "init_security_dir",
    "render_config",
    "template_text",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The roles that get a certificate (its common name) and a configuration file.
ROLES = ("planner", "teleop", "bridge", "monitor")
#: Names every certificate is valid for, beside the role itself (name checks are off in the
#: shipped configurations: identity is the CA and the common name).
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")
#: Validity of the CA and of the role certificates [days].
CA_DAYS = 3650
ROLE_DAYS = 365


@dataclass(frozen=True, slots=True)
class SecurityFiles:
    """What :func:`init_security_dir` wrote.

    Attributes:
        directory: The absolute directory.
        ca_certificate: ``ca.pem``.
        configs: role -> its Zenoh configuration file (``<role>.json5``).
    """

    directory: Path
    ca_certificate: Path
    configs: dict[str, Path]

    def certificate(self, role: str) -> Path:
        """``<role>.pem``."""
        return self.directory / f"{_role(role)}.pem"

    def key(self, role: str) -> Path:
        """``<role>.key``."""
        return self.directory / f"{_role(role)}.key"


def _role(role: str) -> str:
    if role not in ROLES:
        raise ConfigError(f"role={role!r}; expected one of {', '.join(ROLES)}")
    return role


def template_text(role: str) -> str:
    """The shipped Zenoh configuration template of ``role`` (``${keys}`` marks the directory)."""
    return (
        resources.files("throwopt")
        .joinpath("data", "zenoh", f"{_role(role)}.json5")
        .read_text(encoding="utf-8")
    )


def render_config(role: str, directory: str | os.PathLike[str]) -> str:
    """The configuration of ``role`` with its certificate files in ``directory``."""
    path = json.dumps(str(Path(directory).resolve()))[1:-1]  # escaped for a JSON5 string
    return Template(template_text(role)).substitute(keys=path)


def _planned_files(directory: Path) -> list[Path]:
    names = ["ca.pem", "ca.key"]
    for role in ROLES:
        names += [f"{role}.pem", f"{role}.key", f"{role}.json5"]
    return [directory / name for name in names]


def init_security_dir(
    directory: str | os.PathLike[str],
    *,
    hosts: tuple[str, ...] = (),
    now: datetime.datetime | None = None,
) -> SecurityFiles:
    """Make a CA, a certificate and key per role and the roles' Zenoh configuration files in
    ``directory`` (created if missing; an existing file is never overwritten).

    Args:
        directory: Where to write.
        hosts: Extra DNS names or IP addresses the certificates are valid for (beside
            :data:`DEFAULT_HOSTS` and the role).
        now: The certificates' start of validity (default: now, UTC, less an hour of clock
            skew).

    Raises:
        ConfigError: ``directory`` is a file, a planned file exists already, or it cannot be
            written.
    """
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError as exc:  # a dependency of the package; missing only in a broken install
        raise ConfigError(f"security init needs the 'cryptography' package: {exc}") from exc

    target = Path(directory)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"security directory {target} is a file, not a directory")
    existing = [p.name for p in _planned_files(target) if p.exists()]
    if existing:
        raise ConfigError(
            f"security directory {target} already holds {', '.join(existing)}; "
            "refusing to overwrite (choose a new directory)"
        )
    names: list[x509.GeneralName] = []
    for host in (*DEFAULT_HOSTS, *hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if not host or any(c.isspace() or c in "/\\" for c in host):
                raise ConfigError(
                    f"host={host!r} is neither an IP address nor a DNS name"
                ) from None
            try:
                names.append(x509.DNSName(host))
            except ValueError as exc:
                raise ConfigError(f"host={host!r} is not a DNS name x509 takes ({exc})") from None
    start = (now or datetime.datetime.now(datetime.UTC)) - datetime.timedelta(hours=1)
    try:
        made = not target.exists()
        target.mkdir(parents=True, exist_ok=True)
        if made:  # a folder of its own: only its owner reads the keys (an existing one is kept)
            target.chmod(0o700)
    except OSError as exc:
        raise ConfigError(f"cannot create the security directory {target}: {exc}") from exc
    target = target.resolve()

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "throwopt"),
            # one CA is told from another by name too (a fresh one at each init)
            x509.NameAttribute(NameOID.COMMON_NAME, f"throwopt CA {os.urandom(4).hex()}"),
        ]
    )
    ca_ski = x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key())
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + datetime.timedelta(days=CA_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(ca_ski, critical=False)
        .sign(ca_key, hashes.SHA256())
    )

    def key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
        return key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    def write(name: str, data: bytes, mode: int) -> Path:
        path = target / name
        try:  # O_EXCL: a file that appeared meanwhile is not overwritten either
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
        except OSError as exc:
            raise ConfigError(f"cannot write {path}: {exc}") from exc
        return path

    ca_path = write("ca.pem", ca_cert.public_bytes(serialization.Encoding.PEM), 0o644)
    write("ca.key", key_pem(ca_key), 0o600)
    configs: dict[str, Path] = {}
    for role in ROLES:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(
                x509.Name(
                    [
                        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "throwopt"),
                        x509.NameAttribute(NameOID.COMMON_NAME, role),
                    ]
                )
            )
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(start + datetime.timedelta(days=ROLE_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([x509.DNSName(role), *names]), False)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        write(f"{role}.pem", cert.public_bytes(serialization.Encoding.PEM), 0o644)
        write(f"{role}.key", key_pem(key), 0o600)
        configs[role] = write(f"{role}.json5", render_config(role, target).encode(), 0o644)
    logger.info("security directory %s: a CA and %s", target, ", ".join(ROLES))
    return SecurityFiles(directory=target, ca_certificate=ca_path, configs=configs)

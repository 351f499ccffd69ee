"""Zenoh sessions and key names: the one place that knows how throwopt talks on the network.

Defaults (no ``--config``): peer mode, multicast scouting off, no listener unless ``--listen`` is
given (Zenoh's own peer default would listen on every interface, ``tcp/[::]:0``), and connect
endpoints retried quickly (100 ms growing to 1 s), so that a client whose planner restarts finds
it again within about a second.

``--config ZENOH.json5`` loads a Zenoh configuration file as Zenoh documents it
(https://zenoh.io/docs/manual/configuration/): routers, TLS (``tls/...`` endpoints and
``transport/link/tls``), access control (``access_control``) and everything else are then
configuration. Command-line ``--zenoh-mode``, ``--listen`` and ``--connect`` override the file;
the file overrides the defaults above, except that multicast scouting stays off unless the file
turns it on, and that a file which sets no top-level ``listen/endpoints`` listens on none
(Zenoh's own default, every interface, is never taken silently: with it, a file of only
``{mode: "peer"}`` would have the planner service listen on ``*:<random port>`` while it
announces no endpoint; a ``listen`` key elsewhere, such as ``scouting/multicast/listen``, sets no
endpoint). The file must hold a JSON5 object; which keys it sets is read with the ``json5``
package, the configuration itself by Zenoh.

Mutual TLS and access control: ``throwopt security init DIR`` writes a CA, a certificate per
role and each role's configuration file (:mod:`throwopt.net.security`); every program then takes
``--config DIR/<role>.json5``. A file whose TLS section names a missing file, or a shipped
template whose ``${keys}`` is not filled in, is refused with the file's name. The log says the
endpoints in effect and whether mutual TLS and access control are on.

A router-mode session (``--zenoh-mode router``) relays between peers and clients that only know the
router's endpoint: start one, point ``--connect`` of every program at it
(``tests/test_transport.py`` runs that on loopback).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import json5
import zenoh

from throwopt.errors import ConfigError

__all__ = [
    "KEY_PREFIX",
    "PLAN_KEY",
    "SessionSettings",
    "add_zenoh_arguments",
    "build_config",
    "connect_endpoints",
    "endpoints_in_effect",
    "listen_endpoints",
    "mocap_key",
    "open_session",
    "settings_from_args",
    "status_key",
    "telemetry_key",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Every throwopt key lives under this prefix; the ``v1`` is the wire schema version.
KEY_PREFIX = "throwopt/v1"
#: The planner service's queryable.
PLAN_KEY = f"{KEY_PREFIX}/plan"
MODES = ("peer", "client", "router")


def _segment(name: str, what: str) -> str:
    if not name or any(c in name for c in "/*$?#") or name.strip() != name:
        raise ConfigError(f"{what}={name!r} must be a non-empty key segment without / * $ ? #")
    return name


def telemetry_key(client: str) -> str:
    """``throwopt/v1/telemetry/<client>``: per-tick telemetry of one teleop client."""
    return f"{KEY_PREFIX}/telemetry/{_segment(client, 'client')}"


def status_key(client: str) -> str:
    """``throwopt/v1/status/<client>``: state changes of one program (ready, safe, stopped...)."""
    return f"{KEY_PREFIX}/status/{_segment(client, 'client')}"


def mocap_key(operator: str) -> str:
    """``throwopt/v1/mocap/<operator>``: arm frames of one tracked operator."""
    return f"{KEY_PREFIX}/mocap/{_segment(operator, 'operator')}"


def process_name(role: str) -> str:
    """A name for this process on the network: ``<role>-<host>-<pid>``."""
    host = socket.gethostname().replace(".", "-") or "host"
    return f"{role}-{host}-{os.getpid()}"


@dataclass(frozen=True, slots=True)
class SessionSettings:
    """How to open a Zenoh session.

    Attributes:
        mode: ``peer`` (default), ``client`` or ``router``.
        listen: Endpoints to listen on, e.g. ``("tcp/127.0.0.1:7447",)``.
        connect: Endpoints to connect to.
        config_path: A Zenoh JSON5 configuration file, applied before the fields above.
        retry_init_ms: First delay between connection attempts [ms].
        retry_max_ms: Largest delay between connection attempts [ms].
        no_listen: Listen on no endpoint, whatever the file says: a querier that only
            connects (``plan --via zenoh``, ``bench plan --via zenoh`` with a role's file that
            listens, such as the teleop's).
    """

    mode: str | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_path: str | None = None
    retry_init_ms: int = 100
    retry_max_ms: int = 1000
    no_listen: bool = False

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ConfigError(f"zenoh mode={self.mode!r}; expected one of {', '.join(MODES)}")
        for endpoint in (*self.listen, *self.connect):
            if "/" not in endpoint:
                raise ConfigError(
                    f"zenoh endpoint {endpoint!r} must look like <proto>/<address>, "
                    "e.g. tcp/127.0.0.1:7447"
                )


def build_config(settings: SessionSettings) -> zenoh.Config:
    """The Zenoh configuration for ``settings`` (see the module docstring for the precedence)."""
    if settings.config_path is not None:
        path = Path(settings.config_path)
        if not path.is_file():
            raise ConfigError(f"zenoh config file {path} does not exist")
        data = _read_object(path)
        _check_tls_files(path, data)
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError for a bad file
            raise ConfigError(f"zenoh config file {path}: {exc}") from exc
        from_file = json.loads(config.get_json("scouting/multicast/enabled") or "null")
        if from_file is None:
            config.insert_json5("scouting/multicast/enabled", "false")
        if not _sets_listen_endpoints(data):
            config.insert_json5("listen/endpoints", "[]")
    else:
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", "[]")
        config.insert_json5(
            "connect/retry",
            json.dumps(
                {
                    "period_init_ms": settings.retry_init_ms,
                    "period_max_ms": settings.retry_max_ms,
                    "period_increase_factor": 2,
                }
            ),
        )
    try:
        if settings.mode is not None:
            config.insert_json5("mode", json.dumps(settings.mode))
        if settings.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
        if settings.no_listen:
            config.insert_json5("listen/endpoints", "[]")
        if settings.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    except Exception as exc:  # zenoh's ZError on an unparsable endpoint
        raise ConfigError(f"zenoh settings {settings}: {exc}") from exc
    return config


#: What a JSON5 value that is not an object is, for the refusal of a config file.
_JSON5_KINDS: dict[type, str] = {
    list: "an array",
    str: "a string",
    bool: "a boolean",
    int: "a number",
    float: "a number",
    type(None): "null",
}


def _read_object(path: Path) -> dict[str, Any]:
    """The JSON5 object a config file holds (comments, a UTF-8 BOM and the rest of JSON5
    allowed); a file that holds none (``[]``, a string, nothing, a syntax error) is refused:
    Zenoh reads ``[]`` as an empty configuration."""
    text = path.read_text(encoding="utf-8", errors="replace").removeprefix("\ufeff")
    try:
        value = json5.loads(text)
    except ValueError as exc:
        where = str(exc).replace("<string>:", "line ")
        raise ConfigError(f"zenoh config file {path} must hold a JSON5 object: {where}") from exc
    if not isinstance(value, dict):
        raise ConfigError(
            f"zenoh config file {path} must hold a JSON5 object; it holds "
            f"{_JSON5_KINDS.get(type(value), type(value).__name__)} {text.strip()[:20]!r}"
        )
    return value


def _sets_listen_endpoints(data: dict[str, Any]) -> bool:
    """Whether a config file's object sets the top-level ``listen/endpoints`` (then they are the
    file's to say, even when they are Zenoh's defaults); a ``listen`` key elsewhere, such as
    ``scouting/multicast/listen``, does not."""
    section = data.get("listen")
    return isinstance(section, dict) and "endpoints" in section


#: The certificate and key files a ``transport/link/tls`` section may name.
_TLS_FILES = (
    "root_ca_certificate",
    "listen_certificate",
    "listen_private_key",
    "connect_certificate",
    "connect_private_key",
)


def _check_tls_files(path: Path, data: dict[str, Any]) -> None:
    """Refuse a config file whose TLS section names a file that does not exist, or that is a
    shipped template (``${keys}`` not filled in), with what to do instead of Zenoh's error."""
    tls: Any = data
    for part in ("transport", "link", "tls"):
        tls = tls.get(part) if isinstance(tls, dict) else None
    if not isinstance(tls, dict):
        return
    for name in _TLS_FILES:
        value = tls.get(name)
        if not isinstance(value, str):
            continue
        if "${keys}" in value:
            raise ConfigError(
                f"zenoh config file {path} is a template (transport/link/tls/{name}={value!r}): "
                "run `throwopt security init DIR` and pass DIR/<role>.json5"
            )
        if not Path(value).is_file():
            raise ConfigError(
                f"zenoh config file {path}: transport/link/tls/{name}={value!r} does not exist"
            )


def _endpoints_of(config: zenoh.Config, section: str) -> list[str]:
    value = json.loads(config.get_json(f"{section}/endpoints") or "[]")
    if isinstance(value, dict):  # per mode
        mode = json.loads(config.get_json("mode") or "null") or "peer"
        value = value.get(mode, [])
    return [str(v) for v in value] if isinstance(value, list) else []


def listen_endpoints(settings: SessionSettings) -> list[str]:
    """The endpoints a session of ``settings`` listens on (from the file or the options), for
    the programs' announcements."""
    return _endpoints_of(build_config(settings), "listen")


def connect_endpoints(settings: SessionSettings) -> list[str]:
    """The endpoints a session of ``settings`` connects to (from the file or the options)."""
    return _endpoints_of(build_config(settings), "connect")


def endpoints_in_effect(settings: SessionSettings) -> dict[str, list[str]]:
    """``{"listen": [...], "connect": [...]}`` of a session of ``settings``, after the file and
    the options: what the programs' ``ready`` lines announce."""
    config = build_config(settings)
    return {"listen": _endpoints_of(config, "listen"), "connect": _endpoints_of(config, "connect")}


def _is_on(config: zenoh.Config, key: str) -> bool:
    return json.loads(config.get_json(key) or "null") is True


def open_session(settings: SessionSettings) -> zenoh.Session:
    """Open a Zenoh session; close it with ``session.close()`` (or use it as a context manager).
    The log (INFO) says the endpoints in effect, and whether mutual TLS and access control
    are on."""
    config = build_config(settings)
    try:
        session = zenoh.open(config)
    except Exception as exc:  # zenoh's ZError: port in use, bad endpoint, unreadable key...
        raise ConfigError(f"cannot open a zenoh session with {settings}: {exc}") from exc
    logger.info(
        "zenoh session %s open (mode %s, listen %s, connect %s, mutual TLS %s, access control %s)",
        session.zid(),
        json.loads(config.get_json("mode") or "null") or "peer",
        _endpoints_of(config, "listen"),
        _endpoints_of(config, "connect"),
        "on" if _is_on(config, "transport/link/tls/enable_mtls") else "off",
        "on" if _is_on(config, "access_control/enabled") else "off",
    )
    return session


def add_zenoh_arguments(
    parser: argparse.ArgumentParser,
    *,
    default_connect: Sequence[str] = (),
    default_listen: Sequence[str] = (),
) -> None:
    """Add ``--zenoh-mode``, ``--listen``, ``--connect`` and ``--config`` to a parser."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-mode",
        dest="zenoh_mode",
        choices=MODES,
        default=None,
        help="zenoh session mode (default: peer)",
    )
    group.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=None,
        help="listen on this endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)"
        + (f"; default {', '.join(default_listen)}" if default_listen else ""),
    )
    group.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=None,
        help="connect to this endpoint (repeatable)"
        + (f"; default {', '.join(default_connect)}" if default_connect else ""),
    )
    group.add_argument(
        "--config",
        metavar="ZENOH.json5",
        default=None,
        help="a Zenoh configuration file (routers, TLS, access control...)",
    )
    parser.set_defaults(
        _zenoh_default_connect=tuple(default_connect),
        _zenoh_default_listen=tuple(default_listen),
    )


def settings_from_args(args: argparse.Namespace) -> SessionSettings:
    """The :class:`SessionSettings` of parsed ``add_zenoh_arguments`` options."""
    listen = args.listen if args.listen else getattr(args, "_zenoh_default_listen", ())
    connect = args.connect if args.connect else getattr(args, "_zenoh_default_connect", ())
    if args.config is not None and not args.listen:
        listen = ()
    if args.config is not None and not args.connect:
        connect = ()
    return SessionSettings(
        mode=args.zenoh_mode,
        listen=tuple(listen),
        connect=tuple(connect),
        config_path=args.config,
    )

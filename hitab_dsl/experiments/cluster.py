"""Where an experiment's tasks run: an embedded Dask cluster on loopback, or an existing
scheduler, over TLS when it is not on this machine (docs/experiments.md, "Clusters beyond
this machine").

- No ``--scheduler``: a ``LocalCluster`` on 127.0.0.1, processes with one thread each.
- ``tls://HOST:PORT``: certificates from ``--security FILE`` or from Dask's configuration
  (``distributed.comm.tls.ca-file``, ``.client.cert``, ``.client.key``); encryption is
  required both ways. Without certificates it is refused, saying where to put them.
- ``tcp://HOST:PORT`` on loopback (127.0.0.0/8, ::1, localhost): as it is.
- ``tcp://`` anywhere else is refused before anything is sent (a task carries the library's
  text) unless ``--insecure``, which says what it accepts.

A security file is data, read through :mod:`hitab_dsl.reading`::

    ca_file = "certs/ca.pem"      # the authority the scheduler's and workers' certificates
    cert = "certs/client.pem"     #   are signed by; this client's certificate
    key = "certs/client.key"      # its key (leave out when ``cert`` holds it)

Paths are relative to the file. Each must be a regular file.
"""

from __future__ import annotations

import ipaddress
import tomllib
from pathlib import Path
from typing import Any, Callable

from hitab_dsl.reading import EXPERIMENT_BYTES, UnreadableInput, read_text, regular_file_stat

SCHEMES = ("tcp://", "tls://")
SECURITY_KEYS = ("ca_file", "cert", "key")


class ClusterError(RuntimeError):
    """The cluster cannot be used as asked: a bad address, missing certificates, a bad
    security file, a scheduler that does not answer."""


def host_of(address: str) -> str:
    rest = address.split("://", 1)[1]
    if rest.startswith("["):  # [::1]:8786
        return rest[1:rest.index("]")]
    return rest.rsplit(":", 1)[0]


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(address: str, *, insecure: bool = False) -> str | None:
    """Refuse an address that is not one (ClusterError), or plain TCP off this machine
    unless ``insecure``; returns the warning to give, if any. Decided from the address
    alone: nothing is sent."""
    if not address.startswith(SCHEMES) or ":" not in address.split("://", 1)[1]:
        raise ClusterError(f"a scheduler address looks like tls://HOST:PORT (or tcp:// on "
                           f"this machine), not {address!r}")
    host = host_of(address)
    if address.startswith("tls://") or is_loopback(host):
        return None
    if not insecure:
        raise ClusterError(f"{address} is plain TCP to another machine: tasks (the library's "
                           "text, the results) would travel unencrypted and anyone on the "
                           "network could submit work to its workers. Use tls:// with "
                           "certificates (--security FILE or Dask's configuration), or "
                           "--insecure to accept it on a network you trust")
    return f"warning: {address} is plain TCP (--insecure): tasks travel unencrypted"


def security_from_file(path: str | Path):
    """A ``distributed.Security`` requiring encryption, from a security file (module doc)."""
    from distributed.security import Security

    path = Path(path)
    try:
        text = read_text(path, EXPERIMENT_BYTES)
    except UnreadableInput as error:
        raise ClusterError(f"{path}: cannot read the security file: it {error.reason}") \
            from None
    except OSError as error:
        raise ClusterError(f"{path}: cannot read the security file: "
                           f"{error.strerror or error}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ClusterError(f"{path}: not valid TOML: {error}") from None
    problems = []
    for key in data:
        if key not in SECURITY_KEYS:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(key, SECURITY_KEYS) or "keys: " + ", ".join(SECURITY_KEYS)
            problems.append(f"`{key}`: unknown key ({hint})")
    files: dict[str, str] = {}
    for key in SECURITY_KEYS:
        value = data.get(key)
        if value is None:
            if key != "key":
                problems.append(f"`{key}`: missing (the path of a PEM file)")
            continue
        if not isinstance(value, str):
            problems.append(f"`{key}`: must be a path, not {value!r}")
            continue
        file = (path.parent / value)
        try:
            regular_file_stat(file)
        except (UnreadableInput, OSError) as error:
            problems.append(f"`{key}`: {file}: " + (
                f"it {error.reason}" if isinstance(error, UnreadableInput)
                else error.strerror or str(error)))
            continue
        files[key] = str(file)
    if problems:
        raise ClusterError(f"{path}: " + "; ".join(problems))
    return Security(tls_ca_file=files["ca_file"], tls_client_cert=files["cert"],
                    tls_client_key=files.get("key"), require_encryption=True)


def _configured_security():
    """Dask's configured certificates as a Security, or None when none are configured."""
    from distributed.security import Security

    security = Security(require_encryption=True)
    if not security.tls_ca_file or not security.tls_client_cert:
        return None
    return security


def connect(scheduler: str | None, workers: int | None, note: Callable[[str], None], *,
            security: str | Path | None = None, insecure: bool = False) -> tuple[Any, Any]:
    """(a Dask client, the LocalCluster made for it or None)."""
    import logging
    import os
    import sys
    import warnings

    from distributed import Client, LocalCluster

    if scheduler is not None:
        warning = check_address(scheduler, insecure=insecure)
        if warning:
            note(warning)
        chosen = security_from_file(security) if security is not None else None
        if scheduler.startswith("tls://"):
            chosen = chosen or _configured_security()
            if chosen is None:
                raise ClusterError(f"{scheduler} is TLS, and no certificates are given: "
                                   "--security FILE (ca_file, cert, key), or Dask's "
                                   "configuration distributed.comm.tls.ca-file and "
                                   "distributed.comm.tls.client.cert/.key")
        try:
            return Client(scheduler, timeout="20s", security=chosen), None
        except (OSError, TimeoutError) as error:
            raise ClusterError(f"cannot reach the scheduler at {scheduler}: {error}") from None
    if security is not None or insecure:
        raise ClusterError("--security and --insecure go with --scheduler")
    # A command stopped by SIGTERM or Ctrl-C kills its workers at once (cli/main.py); the
    # resource tracker multiprocessing starts then cleans up their semaphores and warns that
    # it did, after the command's last line. It takes its -W options from this process's.
    quiet = "ignore:resource_tracker:UserWarning"
    if quiet not in sys.warnoptions:
        sys.warnoptions.append(quiet)
    count = workers or os.cpu_count() or 1
    with warnings.catch_warnings():
        # The scheduler's small HTTP server moves to a free port when 8787 is taken (another
        # cluster on this machine) and warns: nothing to act on.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               # Its workers' own log (a lost heartbeat as the command is
                               # stopped, with a traceback) is not the user's: a task's error
                               # comes back with its runs.
                               silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


__all__ = ["ClusterError", "check_address", "connect", "is_loopback", "security_from_file"]

"""Certificates for zenoh's mutual TLS: a throwaway CA, the router's certificate and one client certificate
per role, made with the ``openssl`` command.

The CA's private key never enters the output folder (the folder the processes mount): it is made in a
private temporary folder and deleted once every certificate is signed, so nothing that reads the folder can
sign another.  EC P-256 keys, valid 365 days; each private key is readable by its owner only.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

ROLES = ("robot", "shim", "cloud")
# The names the router's certificate always covers: the host part of the clients' tls/HOST:PORT endpoints
# on one machine (delaylab up dials localhost).
ROUTER_NAMES = ("DNS:localhost", "IP:127.0.0.1")
DAYS = 365
EC = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
SAN = re.compile(r"^(DNS:[A-Za-z0-9*.-]{1,253}|IP:[0-9A-Fa-f.:]{2,45})$")


class CertError(ValueError):
    """Bad input, or no openssl: the message names the option."""


def make_certs(out: Path, extra_names: tuple[str, ...] = ()) -> list[Path]:
    """Write ``ca.pem``, ``router.pem``/``router.key`` and ``ROLE.pem``/``ROLE.key`` for each role into ``out``;
    the router's certificate covers :data:`ROUTER_NAMES` and ``extra_names`` (``DNS:host`` or ``IP:addr``).
    Returns the files written."""
    for name in extra_names:
        if not SAN.match(name):
            raise CertError(f"--san: {name!r} is not DNS:NAME or IP:ADDRESS, e.g. DNS:cloud.lab or IP:10.0.0.5")
    if shutil.which("openssl") is None:
        raise CertError("certs needs the openssl command (Debian/Ubuntu: apt install openssl)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="delaylab-ca-") as ca_dir:  # mode 0700, removed with the CA's key
        ca_key = Path(ca_dir) / "ca.key"
        _private(ca_key)
        _openssl("req", "-x509", *EC, "-keyout", ca_key, "-out", out / "ca.pem", "-days", DAYS,
                 "-subj", "/CN=delaylab CA", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign")
        written = [out / "ca.pem"]
        signed = [("router", "serverAuth", ",".join(ROUTER_NAMES + tuple(extra_names)))]
        signed += [(role, "clientAuth", f"DNS:delaylab-{role}") for role in ROLES]
        for name, usage, names in signed:
            written += _sign(out, Path(ca_dir), name, usage, names)
    return written


def _sign(out: Path, ca_dir: Path, name: str, usage: str, names: str) -> list[Path]:
    key, csr, ext = out / f"{name}.key", ca_dir / f"{name}.csr", ca_dir / f"{name}.ext"
    _private(key)
    _openssl("req", *EC, "-keyout", key, "-out", csr, "-subj", f"/CN=delaylab {name}")
    ext.write_text(f"basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                   f"extendedKeyUsage={usage}\nsubjectAltName={names}\n")
    _openssl("x509", "-req", "-in", csr, "-CA", out / "ca.pem", "-CAkey", ca_dir / "ca.key", "-CAserial",
             ca_dir / "ca.srl", "-CAcreateserial", "-days", DAYS, "-extfile", ext, "-out", out / f"{name}.pem")
    return [out / f"{name}.pem", key]


def _private(path: Path) -> None:
    """An empty file readable by its owner only, before openssl writes a key into it (which keeps its mode)."""
    path.unlink(missing_ok=True)
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))


def _openssl(*args) -> None:
    res = subprocess.run(["openssl", *map(str, args)], capture_output=True, text=True, timeout=60)
    if res.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {res.stderr.strip()[-500:]}")

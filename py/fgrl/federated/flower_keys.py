"""fgrl-flower-keys: the keys of a run over Flower's deployment engine across hosts.

Flower secures a federation with two things (its 1.42 SuperLink and SuperNode):
TLS, where the server shows a certificate that the sites check against a certificate authority
(CA) they were given, and SuperNode authentication, where each site signs with its own private
key whose public half the server registered beforehand; a site it does not know is refused.

    fgrl-flower-keys new KEYS --server-address 10.0.0.5 --sites 2

writes what one server and two sites need:

    KEYS/ca.key                 the CA's private key: stays with whoever issues certificates
    KEYS/server/ca.crt          the CA's certificate
    KEYS/server/server.crt      the server's certificate (for every --server-address, and loopback)
    KEYS/server/server.key      its private key
    KEYS/server/nodes/siteK.pub each site's public key, registered by the server at start
    KEYS/siteK/ca.crt           what site K checks the server with
    KEYS/siteK/node.key         site K's private key
    KEYS/siteK/node.pub         its public half

Each host gets its own part of the tree under a directory of the same layout (the server
KEYS/server, site K's host KEYS/siteK) and is given that directory:
`fgrl-launch --engine flower --flower-keys KEYS ...` (one host running everything reads it all).
A site that would rather make its own key pair runs `fgrl-flower-keys site KEYS/siteK` there and
sends only KEYS/siteK/node.pub to the server's KEYS/server/nodes/. Private keys are mode 600.

Written with the `cryptography` package (which Flower itself uses) rather than openssl scripts,
so that a user needs nothing beyond `make sim` and the same command works everywhere.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import sys
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

LOOPBACK = ("127.0.0.1", "localhost")
"""Always in the server's certificate: its own ServerApp and `flwr run` reach the SuperLink on loopback."""


class KeysError(ValueError):
    """A keys directory that cannot be made or used, in words a user acts on."""


def _private_pem(key: ec.EllipticCurvePrivateKey, form=serialization.PrivateFormat.PKCS8) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, form, serialization.NoEncryption())


def _write(path: Path, data: bytes, *, private: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        raise KeysError(f"{path} exists: keys are never overwritten (remove it first to make new ones)")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _subject_names(addresses: list[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for address in dict.fromkeys([*addresses, *LOOPBACK]):  # in order, once each
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(address)))
        except ValueError:
            names.append(x509.DNSName(address))
    return names


def certificates(addresses: list[str], *, days: int) -> tuple[bytes, bytes, bytes, bytes]:
    """A new CA and a server certificate it signed for these addresses (and loopback), as PEM:
    (CA key, CA certificate, server key, server certificate)."""
    now = datetime.datetime.now(datetime.timezone.utc)
    until = now + datetime.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP384R1())
    ca_name = _name("fgrl run CA")
    ca = (
        x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
                                     encipher_only=False, decipher_only=False), critical=True)
        .sign(ca_key, hashes.SHA384())
    )  # fmt: skip
    server_key = ec.generate_private_key(ec.SECP384R1())
    server = (
        x509.CertificateBuilder().subject_name(_name(addresses[0])).issuer_name(ca_name)
        .public_key(server_key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now).not_valid_after(until)
        .add_extension(x509.SubjectAlternativeName(_subject_names(addresses)), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA384())
    )  # fmt: skip
    pem = serialization.Encoding.PEM
    return _private_pem(ca_key), ca.public_bytes(pem), _private_pem(server_key), server.public_bytes(pem)


def node_key_pair() -> tuple[bytes, bytes]:
    """A SuperNode's key pair as Flower reads them: NIST P-384, OpenSSH private and public formats."""
    key = ec.generate_private_key(ec.SECP384R1())
    public = key.public_key().public_bytes(serialization.Encoding.OpenSSH, serialization.PublicFormat.OpenSSH)
    return _private_pem(key, serialization.PrivateFormat.OpenSSH), public + b"\n"


def write_site(directory: Path) -> Path:
    """node.key and node.pub of one site in directory; returns the public key's path."""
    private, public = node_key_pair()
    _write(directory / "node.key", private, private=True)
    _write(directory / "node.pub", public)
    return directory / "node.pub"


def write_new(keys: Path, addresses: list[str], *, sites: int, days: int) -> None:
    """Everything a server and `sites` sites need, under keys (the layout of this module's doc)."""
    if keys.exists() and any(keys.iterdir()):
        raise KeysError(f"{keys} is not empty: keys are never overwritten (choose a new directory)")
    ca_key, ca, server_key, server = certificates(addresses, days=days)
    _write(keys / "ca.key", ca_key, private=True)
    _write(server_dir(keys) / "ca.crt", ca)
    _write(server_dir(keys) / "server.crt", server)
    _write(server_dir(keys) / "server.key", server_key, private=True)
    for k in range(sites):
        site = site_dir(keys, k)
        _write(site / "ca.crt", ca)
        _write(server_dir(keys) / "nodes" / f"site{k}.pub", write_site(site).read_bytes())


def server_dir(keys: Path) -> Path:
    return keys / "server"


def site_dir(keys: Path, k: int) -> Path:
    return keys / f"site{k}"


def keys_problem(keys: Path, *, server: bool, sites: list[int]) -> str | None:
    """What a host's keys directory lacks for its part of the run (the server's files if it serves,
    each of its sites' files), or None. Every host reads the layout `new` writes: the server
    KEYS/server, site K KEYS/siteK; each host needs only its own part of it."""
    if not keys.is_dir():
        return f"--flower-keys {keys}: no such directory (fgrl-flower-keys makes one; docs/multi-host.md)"
    wanted = [server_dir(keys) / name for name in ("ca.crt", "server.crt", "server.key")] if server else []
    wanted += [site_dir(keys, k) / name for k in sites for name in ("ca.crt", "node.key")]
    missing = [str(path) for path in wanted if not path.is_file()]
    if server and not node_public_keys(keys):
        missing.append(f"{server_dir(keys)}/nodes/*.pub (the public key of every site it admits)")
    return f"--flower-keys: missing {', '.join(missing)}" if missing else None


def node_public_keys(keys: Path) -> list[Path]:
    """The sites a server admits: the public keys in KEYS/server/nodes/."""
    return sorted((server_dir(keys) / "nodes").glob("*.pub"))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgrl-flower-keys", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True)
    new = sub.add_parser("new", help="a CA, the server's certificate and key, and N sites' key pairs")
    new.add_argument("keys", type=Path, help="directory to write (must not hold keys already)")
    new.add_argument(
        "--server-address",
        required=True,
        metavar="HOST[,HOST...]",
        help="the names or IP addresses the sites reach the server by (its certificate's names)",
    )
    new.add_argument("--sites", type=int, default=2, help="how many sites' key pairs to make")
    new.add_argument("--days", type=int, default=365, help="how long the certificates are valid")
    site = sub.add_parser("site", help="one site's own key pair (node.key, node.pub) in DIR")
    site.add_argument("directory", type=Path)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "new":
            addresses = [a.strip() for a in args.server_address.split(",") if a.strip()]
            if not addresses:
                raise KeysError("--server-address names no host")
            if args.sites < 0 or args.days < 1:
                raise KeysError("--sites must be >= 0 and --days >= 1")
            write_new(args.keys, addresses, sites=args.sites, days=args.days)
            print(f"fgrl-flower-keys: wrote {args.keys}/server (the server's) and "
                  f"{', '.join(f'{args.keys}/site{k}' for k in range(args.sites)) or 'no site'}; "
                  f"keep {args.keys}/ca.key apart")  # fmt: skip
        else:
            public = write_site(args.directory)
            print(f"fgrl-flower-keys: wrote {args.directory}/node.key; send {public} to the server's nodes/ "
                  "and put its ca.crt here")  # fmt: skip
    except (KeysError, OSError) as exc:
        print(f"fgrl-flower-keys: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

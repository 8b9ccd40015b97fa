"""fgrl-flower-keys: the certificates and SuperNode keys of a run over Flower, in the forms Flower
1.42 reads them, and each host's keys directory checked before anything starts."""

from __future__ import annotations

import ipaddress

from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.serialization import load_pem_private_key, load_ssh_private_key

from fgrl.federated.flower_keys import keys_problem, main, node_public_keys


def test_new_writes_a_ca_a_server_certificate_for_its_names_and_loopback_and_each_sites_key_pair(tmp_path):
    keys = tmp_path / "keys"
    assert main(["new", str(keys), "--server-address", "10.0.0.5,server.lan", "--sites", "2"]) == 0
    ca = x509.load_pem_x509_certificate((keys / "server" / "ca.crt").read_bytes())
    server = x509.load_pem_x509_certificate((keys / "server" / "server.crt").read_bytes())
    server.verify_directly_issued_by(ca)  # raises if the CA did not sign it
    names = server.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.IPAddress) == [
        ipaddress.ip_address("10.0.0.5"),
        ipaddress.ip_address("127.0.0.1"),
    ]
    assert names.get_values_for_type(x509.DNSName) == ["server.lan", "localhost"]
    assert isinstance(
        load_pem_private_key((keys / "server" / "server.key").read_bytes(), None), ec.EllipticCurvePrivateKey
    )
    for k in (0, 1):
        site = keys / f"site{k}"
        assert (site / "ca.crt").read_bytes() == (keys / "server" / "ca.crt").read_bytes()
        private = load_ssh_private_key((site / "node.key").read_bytes(), None)  # as flower-supernode reads it
        assert isinstance(private, ec.EllipticCurvePrivateKey) and private.curve.name == "secp384r1"
        assert (keys / "server" / "nodes" / f"site{k}.pub").read_bytes() == (site / "node.pub").read_bytes()
    private_files = [keys / "ca.key", keys / "server" / "server.key", keys / "site0" / "node.key"]
    assert all(path.stat().st_mode & 0o777 == 0o600 for path in private_files)
    assert len(node_public_keys(keys)) == 2


def test_keys_are_never_overwritten_and_bad_flags_are_refused(tmp_path, capsys):
    keys = tmp_path / "keys"
    assert main(["new", str(keys), "--server-address", "h", "--sites", "1"]) == 0
    before = (keys / "server" / "server.key").read_bytes()
    assert main(["new", str(keys), "--server-address", "h"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (keys / "server" / "server.key").read_bytes() == before
    assert main(["site", str(keys / "site0")]) == 2  # a site's key pair exists
    assert "exists" in capsys.readouterr().err
    assert main(["new", str(tmp_path / "other"), "--server-address", " , "]) == 2
    assert main(["new", str(tmp_path / "other"), "--server-address", "h", "--days", "0"]) == 2


def test_each_host_needs_only_its_own_part_and_is_told_what_it_lacks(tmp_path):
    keys = tmp_path / "keys"
    assert main(["new", str(keys), "--server-address", "h", "--sites", "2"]) == 0
    assert keys_problem(keys, server=True, sites=[0, 1]) is None  # --role all: everything here
    assert keys_problem(keys, server=False, sites=[1]) is None
    assert "no such directory" in keys_problem(tmp_path / "none", server=False, sites=[0])
    (keys / "site1" / "node.key").unlink()
    assert "site1/node.key" in keys_problem(keys, server=False, sites=[1])
    for pub in node_public_keys(keys):
        pub.unlink()
    assert "nodes/*.pub" in keys_problem(keys, server=True, sites=[])

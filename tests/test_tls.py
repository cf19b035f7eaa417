"""TLS end to end: a scheduler and worker processes with certificates made here (one CA, a
certificate each for the scheduler, the workers and the client), a sweep through them from the
job file's `security` block, and connections without the right certificate refused.
"""

import datetime
import ipaddress
import logging
import os
import socket
import ssl

import jax
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from distributed import Client, LocalCluster, Security

from cli_helpers import cli
from cylsweep.config.job import load_job
from cylsweep.run.executors.dask import worker_environment
from cylsweep.run.executors.local import LocalExecutor
from cylsweep.run.runner import run
from sweep_helpers import KILL_JOB, assert_same_results, read_arrays, read_attrs, write_job

JOB = {**KILL_JOB, "window_size": 3}


def _name(common):
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])


def _certificate(subject, key, issuer, issuer_key, *, ca):
    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(_name(issuer))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        # The key identifiers and usages that strict verification (Python 3.13's default
        # context, VERIFY_X509_STRICT) requires of a chain.
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
            critical=False,
        )
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=ca,
                crl_sign=ca,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
    )
    if not ca:
        names = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
        usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
        builder = builder.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _write(directory, stem, cert, key):
    pem = directory / f"{stem}.pem"
    pem.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path = directory / f"{stem}-key.pem"
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    key_path.chmod(0o600)
    return str(pem), str(key_path)


def make_pki(directory, ca_name="cylsweep test CA", leaves=("scheduler", "worker", "client")):
    """A CA and a certificate signed by it for each of `leaves`: {name: (pem, key)}."""
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _certificate(ca_name, ca_key, ca_name, ca_key, ca=True)
    files = {"ca": _write(directory, "ca", ca, ca_key)}
    for leaf in leaves:
        key = ec.generate_private_key(ec.SECP256R1())
        files[leaf] = _write(
            directory, leaf, _certificate(leaf, key, ca_name, ca_key, ca=False), key
        )
    return files


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module")
def tls_cluster(pki):
    security = Security(
        tls_ca_file=pki["ca"][0],
        tls_scheduler_cert=pki["scheduler"][0],
        tls_scheduler_key=pki["scheduler"][1],
        tls_worker_cert=pki["worker"][0],
        tls_worker_key=pki["worker"][1],
        tls_client_cert=pki["client"][0],
        tls_client_key=pki["client"][1],
        require_encryption=True,
    )
    cluster = LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        protocol="tls://",
        host="127.0.0.1",
        security=security,
        dashboard_address=None,
        worker_dashboard_address=None,
        env=worker_environment(),
        silence_logs=logging.ERROR,
    )
    yield cluster
    cluster.close()


def test_a_sweep_through_tls_matches_the_local_executor(pki, tls_cluster, tmp_path, capsys):
    address = tls_cluster.scheduler_address
    assert address.startswith("tls://127.0.0.1:")
    security = {"ca_file": pki["ca"][0], "cert": pki["client"][0], "key": pki["client"][1]}
    path = write_job(
        tmp_path,
        "tls",
        **JOB,
        executor={"kind": "dask", "scheduler": address, "security": security},
    )
    rc, _, err = cli(capsys, "run", path, "-q")
    assert rc == 0, err
    local = write_job(tmp_path, "local", **JOB)
    job, _ = load_job(local)
    run(job, resume=False, overwrite=False, executor=LocalExecutor(jax.local_devices()[:1]))
    assert_same_results(read_arrays(tmp_path / "tls.h5"), read_arrays(tmp_path / "local.h5"))
    assert read_attrs(tmp_path / "tls.h5", "cluster")["cluster"].startswith(f"scheduler {address}")


def _refused(address, security):
    with pytest.raises((OSError, TimeoutError)):
        Client(address, security=security, timeout=3, set_as_default=False)


def _server_answer(address, ca, cert=None, key=None):
    """What the scheduler's TLS port does to a client presenting `cert` (or none): "refused"
    (an alert, a reset or a close during or right after the handshake), "answered" (the
    handshake passed and Dask's first message came) or "waits"."""
    host, port = address.removeprefix("tls://").rsplit(":", 1)
    context = ssl.create_default_context(cafile=ca)
    context.check_hostname = False
    if cert is not None:
        context.load_cert_chain(cert, key)
    with socket.create_connection((host, int(port)), timeout=3) as raw:
        try:
            with context.wrap_socket(raw) as tls:
                return "refused" if tls.recv(1) == b"" else "answered"
        except TimeoutError:
            return "waits"
        except (ssl.SSLError, ConnectionResetError, BrokenPipeError):
            return "refused"


def test_a_client_without_the_certificate_is_refused(pki, tls_cluster, tmp_path):
    address = tls_cluster.scheduler_address
    ca = pki["ca"][0]
    assert _server_answer(address, ca) == "refused"  # no client certificate
    other = make_pki(tmp_path, ca_name="another CA", leaves=("client",))
    assert _server_answer(address, ca, *other["client"]) == "refused"  # another CA's
    assert _server_answer(address, ca, *pki["client"]) == "answered"  # the right one
    _refused(address.replace("tls://", "tcp://"), None)  # plain TCP to the TLS port
    foreign = Security(
        tls_ca_file=ca,
        tls_client_cert=other["client"][0],
        tls_client_key=other["client"][1],
        require_encryption=True,
    )
    _refused(address, foreign)
    # The certificate the cluster accepts works with Dask too: the refusals are the TLS's.
    mine = Security(
        tls_ca_file=ca,
        tls_client_cert=pki["client"][0],
        tls_client_key=pki["client"][1],
        require_encryption=True,
    )
    with Client(address, security=mine, timeout=10, set_as_default=False) as client:
        assert client.submit(os.getpid).result() != os.getpid()


def test_a_job_file_with_a_foreign_certificate_is_one_line_exit_2_and_no_file(
    tls_cluster, tmp_path, capsys
):
    other = make_pki(tmp_path, ca_name="another CA", leaves=("client",))
    security = {"ca_file": other["ca"][0], "cert": other["client"][0], "key": other["client"][1]}
    address = tls_cluster.scheduler_address
    executor = {"kind": "dask", "scheduler": address, "security": security, "connect_timeout": 3}
    path = write_job(tmp_path, "foreign", **JOB, executor=executor)
    rc, _, err = cli(capsys, "run", path, "-q")
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"cannot use the Dask scheduler at {address}" in lines[0], lines
    assert not list(tmp_path.glob("*.h5"))

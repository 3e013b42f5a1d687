"""The Python client against `battery-sim serve` with TLS and tokens; the CA and the
server's certificate are made at run time with `cryptography`."""

import datetime
import ipaddress
import os
import pathlib
import subprocess
import tempfile

import grpc
import pytest

from battery_sim import BatterySimError, PlantClient

x509 = pytest.importorskip("cryptography.x509")
from cryptography.hazmat.primitives import hashes, serialization  # noqa: E402
from cryptography.hazmat.primitives.asymmetric import ec  # noqa: E402
from cryptography.x509.oid import NameOID  # noqa: E402

TOKEN = "python-token-0123456789"


def _name(cn):
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _make_pki(d: pathlib.Path):
    """Writes ca.pem, server.pem (for 127.0.0.1 and localhost, signed by the CA), server.key."""
    now = datetime.datetime.now(datetime.timezone.utc)
    valid = dict(not_valid_before=now - datetime.timedelta(minutes=5), not_valid_after=now + datetime.timedelta(days=1))
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder(subject_name=_name("battery-py CA"), issuer_name=_name("battery-py CA"),
                                public_key=ca_key.public_key(), serial_number=x509.random_serial_number(), **valid)
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                     key_encipherment=False, data_encipherment=False, key_agreement=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    sans = [x509.IPAddress(ipaddress.ip_address("127.0.0.1")), x509.DNSName("localhost")]
    cert = (
        x509.CertificateBuilder(subject_name=_name("127.0.0.1"), issuer_name=ca.subject, public_key=key.public_key(),
                                serial_number=x509.random_serial_number(), **valid)
        .add_extension(x509.SubjectAlternativeName(sans), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    (d / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    (d / "server.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    (d / "server.key").write_bytes(key_pem)
    os.chmod(d / "server.key", 0o600)


@pytest.fixture(scope="module")
def tls_server(battery_sim_bin):
    """(https://127.0.0.1:PORT, directory with ca.pem) of a server with TLS and a token."""
    with tempfile.TemporaryDirectory(prefix="battery-sim-py-tls-") as name:
        d = pathlib.Path(name)
        _make_pki(d)
        (d / "tokens").write_text(f"python {TOKEN} packs=2\n")
        os.chmod(d / "tokens", 0o600)
        proc = subprocess.Popen(
            [str(battery_sim_bin), "serve", "--addr", "127.0.0.1:0", "--tls-cert", str(d / "server.pem"),
             "--tls-key", str(d / "server.key"), "--tokens", str(d / "tokens")],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "RUST_LOG": "warn"},
        )
        line = proc.stdout.readline().strip()
        assert line.startswith("listening on "), line
        yield "https://" + line.removeprefix("listening on "), d
        proc.terminate()
        proc.wait(timeout=10)


def test_tls_with_the_ca_and_a_token_steps_a_pack(tls_server):
    address, d = tls_server
    with PlantClient(address, tls_ca=str(d / "ca.pem"), token=TOKEN) as c:
        pack = c.create_pack(2, observation="outputs")
        r = pack.step([30.0, 30.0])
        with pack.stream() as s:
            r2 = s.send([30.0, 30.0])
        assert (r.step, r2.step) == (1, 2)
        pack.delete()


def test_the_token_comes_from_a_file_or_the_environment(tls_server, monkeypatch):
    address, d = tls_server
    (d / "client.token").write_text(TOKEN + "\n")
    with PlantClient(address, tls_ca=str(d / "ca.pem"), token_file=str(d / "client.token")) as c:
        assert c.server_info().protocol == "battery.v1"
    monkeypatch.setenv("BATTERY_SIM_TOKEN", TOKEN)
    with PlantClient(address, tls_ca=str(d / "ca.pem")) as c:
        assert c.server_info().protocol == "battery.v1"


@pytest.mark.parametrize("token", [None, "python-token-wrong-00000"])
def test_no_token_or_a_wrong_one_is_unauthenticated(tls_server, monkeypatch, token):
    address, d = tls_server
    monkeypatch.delenv("BATTERY_SIM_TOKEN", raising=False)
    with PlantClient(address, tls_ca=str(d / "ca.pem"), token=token) as c:
        with pytest.raises(BatterySimError) as e:
            c.create_pack(1)
    assert e.value.code == grpc.StatusCode.UNAUTHENTICATED


def test_the_quota_of_the_token_is_resource_exhausted(tls_server):
    address, d = tls_server
    with PlantClient(address, tls_ca=str(d / "ca.pem"), token=TOKEN) as c:
        packs = [c.create_pack(1), c.create_pack(1)]
        with pytest.raises(BatterySimError) as e:
            c.create_pack(1)
        for p in packs:
            p.delete()
    assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "quota of 2 packs" in e.value.details


def test_without_the_ca_the_handshake_fails(tls_server):
    address, _ = tls_server
    with PlantClient(address, token=TOKEN) as c:
        with pytest.raises(BatterySimError) as e:
            c.server_info()
    assert e.value.code == grpc.StatusCode.UNAVAILABLE


def test_a_ca_without_https_is_refused():
    with pytest.raises(ValueError, match="https://"):
        PlantClient("127.0.0.1:1", tls_ca="ca.pem")


def test_the_environments_reach_a_tls_server_with_a_token(tls_server, monkeypatch):
    """ChargingEnv and VectorChargingEnv pass tls_ca, token and token_file to their client,
    and without a token take BATTERY_SIM_TOKEN as PlantClient does."""
    from battery_sim.envs import ChargingEnv, VectorChargingEnv

    address, d = tls_server
    ca = str(d / "ca.pem")
    monkeypatch.delenv("BATTERY_SIM_TOKEN", raising=False)
    env = ChargingEnv(address, tls_ca=ca, token=TOKEN, control_step_s=120.0)
    obs, _ = env.reset(seed=3)
    _, reward, *_ = env.step([30.0])
    assert obs.shape == (2,) and reward < 0
    env.close()
    (d / "env.token").write_text(TOKEN + "\n")
    vec = VectorChargingEnv(2, address, tls_ca=ca, token_file=str(d / "env.token"))
    vec.reset(seed=1)
    obs, rewards, *_ = vec.step([[30.0], [30.0]])
    assert obs.shape == (2, 2) and rewards.shape == (2,)
    vec.close()
    monkeypatch.setenv("BATTERY_SIM_TOKEN", TOKEN)
    env = ChargingEnv(address, tls_ca=ca)
    env.step([30.0])
    env.close()


def test_an_environment_without_the_token_is_unauthenticated(tls_server, monkeypatch):
    from battery_sim.envs import ChargingEnv

    address, d = tls_server
    monkeypatch.delenv("BATTERY_SIM_TOKEN", raising=False)
    with pytest.raises(BatterySimError) as e:
        ChargingEnv(address, tls_ca=str(d / "ca.pem"))
    assert e.value.code == grpc.StatusCode.UNAUTHENTICATED


def test_the_sb3_vec_env_reaches_a_tls_server_with_a_token(tls_server, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from battery_sim.sb3 import PackVecEnv

    address, d = tls_server
    monkeypatch.delenv("BATTERY_SIM_TOKEN", raising=False)
    env = PackVecEnv(2, address, tls_ca=str(d / "ca.pem"), token=TOKEN)
    obs = env.reset()
    env.step_async([[0.5], [0.5]])
    next_obs, rewards, _, _ = env.step_wait()
    assert obs.shape == next_obs.shape == (2, 2) and rewards.shape == (2,)
    env.close()

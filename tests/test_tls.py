"""Clusters beyond this machine (docs/experiments.md): a scheduler and workers over TLS with
certificates made here, one worker killed mid-run, the rows of the embedded cluster; plain TCP
off this machine refused unless --insecure, decided before anything is sent; security files
checked like every other input."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.experiments.cluster import ClusterError, check_address, security_from_file
from hitab_dsl.experiments.run import ExperimentError, run_experiment
from hitab_dsl.experiments.spec import load_experiment
from hitab_dsl.experiments.store import Store

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"


def _small(folder: Path) -> Path:
    path = folder / "small.toml"
    path.write_text(f'''
name = "small"
library = "{LIBRARY}"
runs = 3
steps = 1500
seed = 9
sample_every = 500
batch = 1

[[treatments]]
name = "swarm"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Swarm50"

[[treatments]]
name = "groups"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Groups10x5"
behaviors = "trained"
''', encoding="utf-8")
    return path


def _certificates(folder: Path) -> dict[str, Path]:
    """A self-signed certificate for 127.0.0.1 (its own authority), made with openssl."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout",
                    str(key), "-out", str(cert), "-days", "2", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True,
                   capture_output=True, timeout=60)
    return {"cert": cert, "key": key}


def _rows(folder: Path) -> list[dict]:
    return sorted(({k: v for k, v in r.items() if k != "seconds"}
                   for r in Store(folder).rows(include_failed=False)),
                  key=lambda r: (r["treatment"], r["run"]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address, insecure, outcome", [
    ("tcp://127.0.0.1:8786", False, None),
    ("tcp://127.4.5.6:8786", False, None),  # all of 127.0.0.0/8 is this machine
    ("tcp://[::1]:8786", False, None),
    ("tcp://localhost:8786", False, None),
    ("tls://192.0.2.10:8786", False, None),
    ("tcp://192.0.2.10:8786", False, ClusterError),
    ("tcp://cluster.example:8786", False, ClusterError),
    ("tcp://192.0.2.10:8786", True, "warning"),
    ("192.0.2.10:8786", False, ClusterError),
    ("ucx://127.0.0.1:8786", False, ClusterError),
])
def test_which_addresses_are_accepted(address, insecure, outcome) -> None:
    if outcome is ClusterError:
        with pytest.raises(ClusterError):
            check_address(address, insecure=insecure)
    elif outcome == "warning":
        assert "unencrypted" in check_address(address, insecure=insecure)
    else:
        assert check_address(address, insecure=insecure) is None


def test_plain_tcp_elsewhere_is_refused_before_anything_runs(tmp_path, capsys) -> None:
    path = _small(tmp_path)
    out = tmp_path / "out"
    # 192.0.2.0/24 is TEST-NET-1: refused from the address alone, nothing is sent to it.
    assert main(["experiment", str(path), "--out", str(out), "--scheduler",
                 "tcp://192.0.2.10:8786"]) == 1
    err = capsys.readouterr().err
    assert "plain TCP to another machine" in err and "--insecure" in err
    assert "Traceback" not in err and not out.exists()
    with pytest.raises(ExperimentError, match="unencrypted"):
        run_experiment(load_experiment(path), out, scheduler="tcp://192.0.2.10:8786")
    assert not out.exists()
    assert main(["experiment", str(path), "--out", str(out), "--insecure"]) == 2  # usage


def test_tls_without_certificates_and_bad_security_files_are_named(tmp_path,
                                                                    monkeypatch) -> None:
    path = _small(tmp_path)
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", "")
    with pytest.raises(ExperimentError, match="no certificates are given: --security FILE"):
        run_experiment(load_experiment(path), tmp_path / "out", scheduler="tls://127.0.0.1:1")
    bad = tmp_path / "security.toml"
    bad.write_text('ca_fil = "ca.pem"\ncert = 3\n', encoding="utf-8")
    with pytest.raises(ClusterError) as caught:
        security_from_file(bad)
    text = str(caught.value)
    assert "`ca_fil`: unknown key (did you mean `ca_file`?)" in text
    assert "`ca_file`: missing" in text and "`cert`: must be a path" in text
    os.mkfifo(tmp_path / "fifo.toml")
    with pytest.raises(ClusterError, match="FIFO"):
        security_from_file(tmp_path / "fifo.toml")
    (tmp_path / "missing.toml").write_text('ca_file = "nothere.pem"\ncert = "nothere.pem"\n')
    with pytest.raises(ClusterError, match="nothere.pem"):
        security_from_file(tmp_path / "missing.toml")


@pytest.mark.slow
def test_a_tls_cluster_with_a_worker_killed_gives_the_embedded_cluster_s_rows(tmp_path,
                                                                              capsys) -> None:
    path = _small(tmp_path)
    embedded = tmp_path / "embedded"
    run_experiment(load_experiment(path), embedded, workers=2)
    certs = _certificates(tmp_path)
    tls = ["--tls-ca-file", str(certs["cert"]), "--tls-cert", str(certs["cert"]),
           "--tls-key", str(certs["key"])]
    security = tmp_path / "security.toml"
    security.write_text('ca_file = "cert.pem"\ncert = "cert.pem"\nkey = "key.pem"\n',
                        encoding="utf-8")
    bin_dir = Path(sys.executable).parent
    port = _free_port()
    address = f"tls://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    scheduler = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--protocol", "tls", "--no-dashboard",
                                  *tls], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
    workers = [subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nthreads", "1",
                                 "--no-dashboard", "--no-nanny", "--name", f"w{i}", *tls],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
               for i in range(2)]
    try:
        out = tmp_path / "out"
        # Plain TCP to a TLS scheduler does not get in.
        with pytest.raises(ExperimentError, match="cannot reach the scheduler"):
            run_experiment(load_experiment(path), tmp_path / "plain",
                           scheduler=f"tcp://127.0.0.1:{port}")
        killed = []

        def progress(state) -> None:
            if state.runs_done >= 1 and not killed:
                workers[0].send_signal(signal.SIGKILL)
                workers[0].wait(timeout=30)
                killed.append(True)

        summary = run_experiment(load_experiment(path), out, scheduler=address,
                                 security=security, progress=progress)
        assert killed and summary.failed == 0 and summary.stored == 6
        assert _rows(out) == _rows(embedded)
        # The CLI's path: --security, resuming what is stored (nothing left to run).
        assert main(["experiment", str(path), "--out", str(out), "--scheduler", address,
                     "--security", str(security), "--resume"]) == 0
        assert "6 run(s) already stored" in capsys.readouterr().err
        # Certificates from Dask's configuration instead of a security file.
        import dask

        with dask.config.set({"distributed.comm.tls.ca-file": str(certs["cert"]),
                              "distributed.comm.tls.client.cert": str(certs["cert"]),
                              "distributed.comm.tls.client.key": str(certs["key"])}):
            again = run_experiment(load_experiment(path), tmp_path / "configured",
                                   scheduler=address)
        assert again.failed == 0 and _rows(tmp_path / "configured") == _rows(embedded)
    finally:
        for process in [*workers, scheduler]:
            process.kill()
            process.wait(timeout=30)

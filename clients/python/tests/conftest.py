"""Fixtures of the client tests: a real rowguard server (ROWGUARD_BIN, default the
repository's target/release/rowguard) on free loopback ports, plain or with TLS and a token."""
from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
from typing import Iterator

import pytest

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent.parent
EXAMPLES = HERE.parent / "examples"
RECORDING = EXAMPLES / "paper60-scenario0.jsonl"
BINARY = os.environ.get("ROWGUARD_BIN", str(ROOT / "target" / "release" / "rowguard"))
TOKEN = "python-client-token-0123456789"
sys.path.insert(0, str(EXAMPLES))


def serve(*extra: str, grpc: str = "127.0.0.1:0",
          http: str = "127.0.0.1:0") -> tuple[subprocess.Popen[str], tuple[str, str]]:
    """Starts `rowguard serve` on free loopback ports (or the ones given); returns the
    process and its (gRPC, REST) addresses."""
    proc = subprocess.Popen(
        [BINARY, "serve", "--grpc-addr", grpc, "--http-addr", http,
         "--warm-up", "false", *extra],
        stderr=subprocess.PIPE, text=True,
        env={k: v for k, v in os.environ.items()
             if not k.startswith("OTEL_") and not k.startswith("ROWGUARD_")},
    )
    assert proc.stderr is not None
    addresses = None
    for line in proc.stderr:
        m = re.search(r"grpc_addr=(\S+) http_addr=(\S+)", line)
        if m:
            addresses = m.group(1), m.group(2)
            break
    assert addresses, "the server logs its addresses"
    return proc, addresses


def stop(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0


@pytest.fixture(scope="session")
def server() -> Iterator[tuple[str, str]]:
    """(gRPC target, REST base) of a plain server."""
    proc, (grpc_addr, http_addr) = serve()
    yield grpc_addr, "http://" + http_addr
    stop(proc)


@pytest.fixture(scope="session")
def secure_server(tmp_path_factory: pytest.TempPathFactory
                  ) -> Iterator[tuple[str, str, pathlib.Path]]:
    """A server that wants TLS (a throwaway CA made with openssl) and a bearer token."""
    d = tmp_path_factory.mktemp("pki")

    def run(*a: str) -> None:
        subprocess.run(a, cwd=d, check=True, capture_output=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    run("openssl", "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem",
        "-subj", "/CN=rowguard test CA", "-days", "1")
    run("openssl", "req", *ec, "-keyout", "server.key", "-out", "server.csr",
        "-subj", "/CN=localhost")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost\n")
    run("openssl", "x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-out", "server.pem", "-days", "1", "-extfile", "san.ext")
    (d / "token").write_text(TOKEN + "\n")
    proc, (grpc_addr, http_addr) = serve(
        "--tls-cert", str(d / "server.pem"), "--tls-key", str(d / "server.key"),
        "--auth-token-file", str(d / "token"))
    port = grpc_addr.rsplit(":", 1)[1], http_addr.rsplit(":", 1)[1]
    yield f"localhost:{port[0]}", f"https://localhost:{port[1]}", d / "ca.pem"
    stop(proc)


@pytest.fixture()
def silent_address() -> Iterator[str]:
    """HOST:PORT of a socket that accepts connections and never answers."""
    import socket
    import threading
    listener = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                held.append(listener.accept()[0])
            except OSError:
                return
    threading.Thread(target=accept, daemon=True).start()
    yield "127.0.0.1:%d" % listener.getsockname()[1]
    for s in held:
        s.close()
    listener.close()

"""Fixtures of the bag tests: a real rowguard server (the Python client's test fixtures,
ROWGUARD_BIN or the repository's target/release/rowguard) and the recorded scenario."""
from __future__ import annotations

import importlib.util
import pathlib
import subprocess
from typing import Iterator

import pytest

HERE = pathlib.Path(__file__).resolve().parent
CLIENT_TESTS = HERE.parent.parent / "python" / "tests"

# The client's fixtures, loaded under another name (this file is `conftest` too).
_spec = importlib.util.spec_from_file_location("client_fixtures", CLIENT_TESTS / "conftest.py")
assert _spec is not None and _spec.loader is not None
client_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(client_fixtures)

BINARY: str = client_fixtures.BINARY
RECORDING: pathlib.Path = client_fixtures.RECORDING


@pytest.fixture(scope="session")
def grpc_target() -> Iterator[str]:
    """The gRPC address of a plain server."""
    proc, (grpc_addr, _) = client_fixtures.serve()
    yield grpc_addr
    client_fixtures.stop(proc)


def rowguard(*args: str) -> str:
    """Runs the rowguard binary; its standard output."""
    done = subprocess.run([BINARY, *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout

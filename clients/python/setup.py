"""Generates the gRPC stubs from the repository's proto/ with grpcio-tools at build time."""
import os
import pathlib

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent.parent / "proto"
OUT = HERE / "rowguard_client"


def generate():
    from grpc_tools import protoc
    import grpc_tools

    OUT.mkdir(parents=True, exist_ok=True)
    include = os.path.join(os.path.dirname(grpc_tools.__file__), "_proto")
    proto = PROTO_ROOT / "rowguard" / "v1" / "rowguard.proto"
    # Generate under rowguard_client/ so the stubs' own imports resolve inside the package.
    staging = HERE / "build" / "proto-staging"
    target = staging / "rowguard_client" / "rowguard" / "v1"
    target.mkdir(parents=True, exist_ok=True)
    text = proto.read_text()
    (target / "rowguard.proto").write_text(text)
    code = protoc.main([
        "grpc_tools.protoc",
        f"-I{staging}",
        f"-I{include}",
        f"--python_out={OUT.parent}",
        f"--grpc_python_out={OUT.parent}",
        str(target / "rowguard.proto"),
    ])
    if code != 0:
        raise RuntimeError(f"protoc failed with {code}")
    for d in [OUT / "rowguard", OUT / "rowguard" / "v1"]:
        (d / "__init__.py").touch()


class BuildWithStubs(build_py):
    def run(self):
        generate()
        super().run()


generate()
setup(cmdclass={"build_py": BuildWithStubs})

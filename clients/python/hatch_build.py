"""A hatchling build hook: generates the protobuf messages (with .pyi type stubs) and the
gRPC stubs from the repository's proto/ into a temporary directory and adds them to the
wheel as `rowguard_client.rowguard.v1`. Nothing is written into the source tree."""
import pathlib
import shutil
import tempfile
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

PROTO = pathlib.Path("proto") / "rowguard" / "v1" / "rowguard.proto"


class GeneratedStubs(BuildHookInterface):  # type: ignore[type-arg]
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        import grpc_tools
        from grpc_tools import protoc

        source = pathlib.Path(self.root).resolve().parent.parent / PROTO
        if not source.is_file():
            raise RuntimeError(f"{source} not found: build the client from a rowguard checkout")
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix="rowguard-client-stubs-"))
        # Staged under rowguard_client/ so the stubs' own imports resolve in the package.
        staged = self._tmp / "in" / "rowguard_client" / "rowguard" / "v1"
        staged.mkdir(parents=True)
        shutil.copy(source, staged / "rowguard.proto")
        out = self._tmp / "out"
        out.mkdir()
        include = pathlib.Path(grpc_tools.__file__).parent / "_proto"
        code = protoc.main([
            "grpc_tools.protoc",
            f"-I{self._tmp / 'in'}",
            f"-I{include}",
            f"--python_out={out}",
            f"--pyi_out={out}",
            f"--grpc_python_out={out}",
            str(staged / "rowguard.proto"),
        ])
        if code != 0:
            raise RuntimeError(f"protoc failed with {code}")
        package = out / "rowguard_client" / "rowguard"
        for d in (package, package / "v1"):
            (d / "__init__.py").touch()
        build_data["force_include"][str(package)] = "rowguard_client/rowguard"

    def finalize(self, version: str, build_data: dict[str, Any], artifact_path: str) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)

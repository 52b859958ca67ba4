# rowguard: one Dockerfile for every build. The runtime stage is the same everywhere.
#
#   Users (a registry reachable):
#     docker build -f deploy/Dockerfile -t rowguard .
#   Offline CI (no registry): build a static binary on the host, then only the runtime
#   stage, taking the binary from the build context instead of the build stage:
#     RUSTFLAGS='-C target-feature=+crt-static' cargo build --release --locked \
#         --target x86_64-unknown-linux-gnu
#   (after `cargo test --release`, `cargo rustc --release --bin rowguard -- -C
#   target-feature=+crt-static` links the same static binary from the dependencies the
#   tests built, in target/release; .ci/run moves it to the path the context stage reads)
#     podman build -f deploy/Dockerfile --target runtime --build-arg BINARY_FROM=context .

ARG BINARY_FROM=build

# ---- build: a static binary, so that the runtime can be FROM scratch ----
FROM docker.io/library/rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
ENV RUSTFLAGS="-C target-feature=+crt-static"
RUN cargo build --release --locked --target x86_64-unknown-linux-gnu --bin rowguard \
 && mkdir -p /out \
 && cp target/x86_64-unknown-linux-gnu/release/rowguard /out/rowguard

# ---- context: the same binary, prebuilt on the host ----
FROM scratch AS context
COPY target/x86_64-unknown-linux-gnu/release/rowguard /out/rowguard

FROM ${BINARY_FROM} AS binary

# ---- runtime: nothing but the binary, as a non-root user ----
FROM scratch AS runtime
COPY --from=binary /out/rowguard /rowguard
USER 65532:65532
EXPOSE 50051 8080
ENV ROWGUARD_GRPC_ADDR=0.0.0.0:50051 \
    ROWGUARD_HTTP_ADDR=0.0.0.0:8080 \
    ROWGUARD_LOG_FORMAT=json
ENTRYPOINT ["/rowguard", "serve"]

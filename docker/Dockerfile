# One image with both binaries (battery-sim, ddpg-agent): Debian bookworm with Debian's
# libtorch 1.13 (CPU) and OpenBLAS, the workspace built in release. Built by
# docker-compose.yml; tested on podman by scripts/compose-test.sh.
#
# RUST_IMAGE is the build stage: any Debian bookworm image with cargo on PATH and
# CARGO_HOME=/usr/local/cargo, the official rust image by default. Where no registry serves it,
# scripts/compose-test.sh passes one it made from a local toolchain (docker/toolchain.Dockerfile).
# DEBIAN_IMAGE is the runtime stage's base, likewise.
ARG RUST_IMAGE=rust:1-bookworm
ARG DEBIAN_IMAGE=debian:bookworm

FROM ${RUST_IMAGE} AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      ca-certificates build-essential pkg-config protobuf-compiler libtorch-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
# The whole workspace (.dockerignore leaves out target/, runs/ and .git).
COPY . .
# Cache mounts keep the crates.io downloads and the target directory between builds, so that
# a rebuild after a source change compiles the workspace's own crates only. The binaries live
# in the mount, so they are copied out of it, less their debug info (the release profile has
# debug = 1, for profiling; symbols stay, so backtraces still name functions).
RUN --mount=type=cache,id=battery-sim-cargo-registry,target=/usr/local/cargo/registry,sharing=locked \
    --mount=type=cache,id=battery-sim-cargo-git,target=/usr/local/cargo/git,sharing=locked \
    --mount=type=cache,id=battery-sim-target,target=/src/target,sharing=locked \
    cargo build --release --locked -p battery-sim -p ddpg-agent \
    && mkdir -p /out \
    && objcopy --strip-debug target/release/battery-sim /out/battery-sim \
    && objcopy --strip-debug target/release/ddpg-agent /out/ddpg-agent

FROM ${DEBIAN_IMAGE}
# Runtime libraries only: libtorch1.13 (which libtorch-dev linked against), OpenBLAS as the
# BLAS it resolves to, and the font the plots use.
RUN apt-get update && apt-get install -y --no-install-recommends \
      libopenblas0-pthread libtorch1.13 fonts-dejavu-core \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /out/battery-sim /out/ddpg-agent /usr/local/bin/
# One BLAS thread: more only contend with the server (as the scripts set it).
ENV OPENBLAS_NUM_THREADS=1
CMD ["battery-sim", "--help"]

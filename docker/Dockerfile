# One image with both binaries: Debian's libtorch and OpenBLAS, the workspace built in release.
# Untested here: no Docker engine runs on the development machines (see README).
FROM debian:bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      ca-certificates curl build-essential pkg-config protobuf-compiler libtorch-dev \
      libopenblas0-pthread fonts-dejavu-core \
    && rm -rf /var/lib/apt/lists/*
RUN curl -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal
ENV PATH=/root/.cargo/bin:$PATH LIBTORCH=/usr
WORKDIR /src
COPY . .
RUN cargo build --release -p battery-sim -p ddpg-agent

FROM debian:bookworm
RUN apt-get update && apt-get install -y --no-install-recommends \
      libtorch1.13 libopenblas0-pthread fonts-dejavu-core \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/battery-sim /src/target/release/ddpg-agent /usr/local/bin/
ENV OPENBLAS_NUM_THREADS=1

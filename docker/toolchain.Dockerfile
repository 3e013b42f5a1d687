# A stand-in for rust:1-bookworm where no registry serves it (scripts/compose-test.sh makes it):
# a Debian bookworm base plus the build context's
#   toolchain/        a rustup toolchain directory's bin/, lib/ and libexec/ (the host's)
#   ca-certificates/  *.crt the host trusts beyond Debian's set (may be empty); the
#                     ca-certificates package that docker/Dockerfile installs adds them
# Same layout as the official image: RUSTUP_HOME=/usr/local/rustup, CARGO_HOME=/usr/local/cargo,
# cargo and rustc on PATH. No C compiler: docker/Dockerfile installs its own build packages, as
# it must on the official image too.
ARG DEBIAN_IMAGE=debian:bookworm
FROM ${DEBIAN_IMAGE}
ENV RUSTUP_HOME=/usr/local/rustup CARGO_HOME=/usr/local/cargo \
    PATH=/usr/local/cargo/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
COPY ca-certificates/ /usr/local/share/ca-certificates/
COPY toolchain/ /usr/local/rustup/toolchains/local/
RUN mkdir -p /usr/local/cargo/bin \
    && for b in cargo rustc rustdoc; do \
         ln -s /usr/local/rustup/toolchains/local/bin/$b /usr/local/cargo/bin/$b; \
       done \
    && cargo --version && rustc --version

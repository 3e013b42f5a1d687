# battery-sim plant server plus a ddpg-agent training against it, for Docker Compose or
# podman-compose; scripts/compose-test.sh runs it on podman (a short training) as a test.
#
#   docker compose up --build            the main job's run: 3000 episodes into ./runs/compose
#
# Settings, from the environment or an .env file (defaults in brackets):
#   AGENT_EPISODES    training episodes [3000]
#   AGENT_RUN         run directory under ./runs [compose]
#   BATTERY_SIM_PORT  the server's port on the host's loopback [50051]
#   BATTERY_SIM_IMAGE the image both services run [battery-sim:latest]
#   RUST_IMAGE, DEBIAN_IMAGE  the build's base images [rust:1-bookworm, debian:bookworm]
x-battery-sim-image: &battery-sim-image
  image: ${BATTERY_SIM_IMAGE:-battery-sim:latest}
  build:
    context: .
    dockerfile: docker/Dockerfile
    args:
      RUST_IMAGE: ${RUST_IMAGE:-rust:1-bookworm}
      DEBIAN_IMAGE: ${DEBIAN_IMAGE:-debian:bookworm}

services:
  battery-sim:
    <<: *battery-sim-image
    # --insecure: no tokens, although it listens beyond loopback (the server refuses that
    # otherwise). Only the compose network and the host's loopback reach it.
    command: ["battery-sim", "serve", "--addr", "0.0.0.0:50051", "--insecure"]
    ports: ["127.0.0.1:${BATTERY_SIM_PORT:-50051}:50051"]
    healthcheck:
      # Exits 0 only if the server creates a pack and steps it (a 0.2 s load).
      test: ["CMD", "battery-sim", "bench", "--endpoint", "http://127.0.0.1:50051",
             "--seconds", "0.2", "--no-baseline"]
      interval: 10s
      timeout: 10s
      retries: 5
  ddpg-agent:
    <<: *battery-sim-image
    depends_on:
      battery-sim: { condition: service_healthy }
    command: ["ddpg-agent", "train", "--endpoint", "http://battery-sim:50051", "--obs", "reduced",
              "--episodes", "${AGENT_EPISODES:-3000}", "--out", "/runs/${AGENT_RUN:-compose}"]
    volumes: ["./runs:/runs"]

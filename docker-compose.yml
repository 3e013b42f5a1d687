# battery-sim plant server plus a ddpg-agent training against it.
# Untested here: no Docker engine runs on the development machines (see README).
services:
  battery-sim:
    build: { context: ., dockerfile: docker/Dockerfile }
    command: ["battery-sim", "serve", "--addr", "0.0.0.0:50051"]
    ports: ["127.0.0.1:50051:50051"]
    healthcheck:
      # Exits 0 only if the server creates a pack and steps it (a 0.2 s load).
      test: ["CMD", "battery-sim", "bench", "--endpoint", "http://127.0.0.1:50051", "--seconds", "0.2", "--no-baseline"]
      interval: 10s
      timeout: 5s
      retries: 5
  ddpg-agent:
    build: { context: ., dockerfile: docker/Dockerfile }
    depends_on:
      battery-sim: { condition: service_healthy }
    command: ["ddpg-agent", "train", "--endpoint", "http://battery-sim:50051", "--obs", "reduced",
              "--episodes", "3000", "--out", "/runs/compose"]
    volumes: ["./runs:/runs"]

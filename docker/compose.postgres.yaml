# docker compose -f docker/compose.postgres.yaml up
# PostgreSQL and two cograph instances on one database: the one holding the
# writer's lease takes deltas; the other is a standby that follows it, serves
# reads, answers deltas 503 `not_writer` (naming the writer) and takes over
# within lease_ms of losing it (README: "Outgrowing one machine"). Not run in
# CI (the CI machine has no registry for images); tests/e2e/postgres.rs
# tests the same topology with in-process instances on a local cluster.
# Tokens are checked (COGRAPH_AUTH in the image); the first admin token:
#   docker compose -f docker/compose.postgres.yaml exec cograph-a cogctl token create \
#     --db postgres://cograph:cograph@postgres:5432/maps --role admin
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: cograph
      POSTGRES_PASSWORD: cograph
      POSTGRES_DB: maps
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "cograph", "-d", "maps"]
      interval: 2s
      retries: 30
  cograph-a:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      COGRAPH_DB: postgres://cograph:cograph@postgres:5432/maps
      COGRAPH_ADVERTISE: http://cograph-a:8080
    ports:
      - "8080:8080"
      - "50051:50051"
    depends_on:
      postgres:
        condition: service_healthy
  cograph-b:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      COGRAPH_DB: postgres://cograph:cograph@postgres:5432/maps
      COGRAPH_ADVERTISE: http://cograph-b:8080
    ports:
      - "8081:8080"
      - "50052:50051"
    depends_on:
      postgres:
        condition: service_healthy
volumes:
  pgdata:

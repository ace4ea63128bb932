# Multi-stage build of cograph-server. Build from the repository root:
#   docker build -f docker/Dockerfile -t cograph .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p cograph-server -p cogctl

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/cograph cograph && mkdir -p /var/lib/cograph && chown cograph /var/lib/cograph
COPY --from=build /src/target/release/cograph-server /usr/local/bin/
COPY --from=build /src/target/release/cogctl /usr/local/bin/
USER cograph
VOLUME /var/lib/cograph
# A container listens on all its interfaces, so tokens are checked. The first
# admin token: docker compose exec cograph cogctl token create --db /var/lib/cograph/cograph.db --role admin
ENV COGRAPH_HTTP=0.0.0.0:8080 COGRAPH_GRPC=0.0.0.0:50051 COGRAPH_DB=/var/lib/cograph/cograph.db COGRAPH_AUTH=true
EXPOSE 8080 50051
ENTRYPOINT ["cograph-server"]

# docker compose -f docker/compose.yaml up
# Tokens are checked (COGRAPH_AUTH in the image); make the first admin token with
#   docker compose -f docker/compose.yaml exec cograph cogctl token create --db /var/lib/cograph/cograph.db --role admin
services:
  cograph:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
      - "50051:50051"
    volumes:
      - cograph-data:/var/lib/cograph
    restart: unless-stopped
volumes:
  cograph-data:

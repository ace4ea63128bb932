# docker compose -f docker/compose.yaml up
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

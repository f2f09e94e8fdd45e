# A LAPTOP DEMO ONLY: the server stack without certificates or access control,
# plain TCP on 7447. Anyone who reaches the port can command the fleet, answer
# its groundings and read its cameras; never use it where a drone flies.
#
#   docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.laptop-plain-tcp.yml up --build
#
# Drones (or fly0-sim world on the same laptop) connect to tcp/<host>:7447.
# `!reset` needs Docker Compose 2.24 or newer.

services:
  zenohd:
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    volumes: !reset []

  cloud-a:
    volumes: !reset []
    environment:
      FLY0_ZENOH_CONNECT: tcp/zenohd:7447
      FLY0_ZENOH_TLS_CA: ""
      FLY0_ZENOH_TLS_CERTIFICATE: ""
      FLY0_ZENOH_TLS_PRIVATE_KEY: ""

  cloud-b:
    volumes: !reset []
    environment:
      FLY0_ZENOH_CONNECT: tcp/zenohd:7447
      FLY0_ZENOH_TLS_CA: ""
      FLY0_ZENOH_TLS_CERTIFICATE: ""
      FLY0_ZENOH_TLS_PRIVATE_KEY: ""

# syntax=docker/dockerfile:1
# The server image: fly0-cloud (the grounding service) and fly0-sim (whose
# `mllm` subcommand is the simulated OpenAI-compatible model of the default
# compose profile). Built from the repository root:
#   docker build -f deploy/Dockerfile -t fly0-server .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p fly0-cloud -p fly0-sim \
 && mkdir -p /out \
 && cp target/release/fly0-cloud target/release/fly0-sim /out/

FROM debian:bookworm-slim
# ca-certificates: rustls checks a hosted API's certificate against them.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /out/ /usr/local/bin/
COPY deploy/cloud.example.toml /etc/fly0/cloud.toml
USER 65534:65534
ENTRYPOINT ["fly0-cloud"]
CMD ["serve", "--config", "/etc/fly0/cloud.toml"]

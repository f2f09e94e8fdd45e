# Fly0's server side: one zenoh router, two grounding replicas and a model.
#
#   docker compose -f deploy/docker-compose.yml up --build
#
# Drones connect their fly0-edge to tcp/<server>:7447 (zenoh.mode = "client",
# zenoh.connect = ["tcp/<server>:7447"] in edge.toml) and spread their
# queries over the replicas they see alive. Health and Prometheus metrics:
# http://<server>:9464/healthz and /metrics (cloud-a), :9465 (cloud-b).
#
# The model, by FLY0_MLLM_URL / FLY0_MLLM_MODEL (and FLY0_MLLM_API_KEY):
# * default: the simulated MLLM (no GPU), to try the stack end to end;
# * vLLM on this server's GPU:
#     FLY0_MLLM_URL=http://vllm:8000/v1 FLY0_MLLM_MODEL=Qwen/Qwen2.5-VL-7B-Instruct \
#       docker compose -f deploy/docker-compose.yml --profile vllm up --build
# * a hosted OpenAI-compatible API: its base URL, model and key.
# The coordinate convention follows the model name (cloud/README.md).

name: fly0

x-cloud: &cloud
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: fly0-server:0.2.0
  restart: unless-stopped
  depends_on: [zenohd]
  environment: &cloud-env
    FLY0_MLLM_URL: ${FLY0_MLLM_URL:-http://sim-mllm:8000/v1}
    FLY0_MLLM_MODEL: ${FLY0_MLLM_MODEL:-Qwen/Qwen2.5-VL-32B-Instruct}
    FLY0_MLLM_API_KEY: ${FLY0_MLLM_API_KEY:-}
    FLY0_ZENOH_MODE: client
    FLY0_ZENOH_CONNECT: tcp/zenohd:7447
    FLY0_OPS_LISTEN: 0.0.0.0:9464
    RUST_LOG: ${RUST_LOG:-info}

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports: ["7447:7447/tcp"]

  cloud-a:
    <<: *cloud
    environment:
      <<: *cloud-env
      FLY0_REPLICA: cloud-a
    ports: ["9464:9464/tcp"]

  cloud-b:
    <<: *cloud
    environment:
      <<: *cloud-env
      FLY0_REPLICA: cloud-b
    ports: ["9465:9464/tcp"]

  # The simulated model (default). Its profile answers as Qwen2.5-VL-32B.
  sim-mllm:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: fly0-server:0.2.0
    restart: unless-stopped
    entrypoint: ["fly0-sim"]
    command: ["mllm", "--listen", "0.0.0.0:8000", "--profile", "qwen2.5-vl-32b"]

  # A real model on this server's GPU (profile "vllm"); weights are cached
  # in HF_HOME on the host.
  vllm:
    profiles: ["vllm"]
    image: vllm/vllm-openai:latest
    restart: unless-stopped
    ipc: host
    command: ["--model", "${FLY0_MLLM_MODEL:-Qwen/Qwen2.5-VL-7B-Instruct}", "--max-model-len", "8192"]
    environment:
      HF_TOKEN: ${HF_TOKEN:-}
    volumes:
      - ${HF_HOME:-~/.cache/huggingface}:/root/.cache/huggingface
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]

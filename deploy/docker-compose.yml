# Fly0's server side: one zenoh router, two grounding replicas and a model,
# on the fleet's secure link (deploy/SECURITY.md): the router takes mutual TLS
# only, and its access control (deploy/zenohd.json5) lets each drone, replica
# and operator use only its own keys.
#
#   # once, on an offline machine: the authority, and the server's identities
#   fly0-cloud certs init --dir ~/fly0-ca
#   fly0-cloud certs issue --dir ~/fly0-ca --out-dir deploy/pki --role router --name zenohd --san zenohd --san <server name or IP>
#   for r in cloud-a cloud-b; do fly0-cloud certs issue --dir ~/fly0-ca --out-dir deploy/pki --role replica --name $r; done
#   cp ~/fly0-ca/ca.pem deploy/pki/          # never ca.key
#   chown 65534:65534 deploy/pki/cloud-*.key # the replicas run as nobody
#   # each drone's pair goes to that drone only:
#   fly0-cloud certs issue --dir ~/fly0-ca --out-dir uav-1-pki --role uav --name uav-1
#   docker compose -f deploy/docker-compose.yml up --build
#
# Each container mounts the CA certificate and its own pair, nothing else.
#
# Drones connect fly0-edge to tls/<server>:7447 with their own certificate
# ([zenoh.tls] in edge.toml, [cloud] replicas = ["cloud-a", "cloud-b"]) and
# spread their queries over the replicas they see alive. Health and
# Prometheus metrics: http://<server>:9464/healthz and /metrics (cloud-a),
# :9465 (cloud-b). Another fleet: regenerate deploy/zenohd.json5 with the
# command in its header.
#
# A laptop demo without certificates, plain TCP on 7447 (never on a network
# a drone flies over):
#   docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.laptop-plain-tcp.yml up --build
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
    FLY0_ZENOH_CONNECT: tls/zenohd:7447
    FLY0_ZENOH_TLS_CA: /etc/fly0/pki/ca.pem
    FLY0_OPS_LISTEN: 0.0.0.0:9464
    RUST_LOG: ${RUST_LOG:-info}

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["-c", "/etc/zenoh/zenohd.json5"]
    volumes:
      - ./zenohd.json5:/etc/zenoh/zenohd.json5:ro
      - ${FLY0_PKI:-./pki}/ca.pem:/etc/zenoh/pki/ca.pem:ro
      - ${FLY0_PKI:-./pki}/zenohd.pem:/etc/zenoh/pki/zenohd.pem:ro
      - ${FLY0_PKI:-./pki}/zenohd.key:/etc/zenoh/pki/zenohd.key:ro
    ports: ["7447:7447/tcp"]

  cloud-a:
    <<: *cloud
    environment:
      <<: *cloud-env
      FLY0_REPLICA: cloud-a
      FLY0_ZENOH_TLS_CERTIFICATE: /etc/fly0/pki/cloud-a.pem
      FLY0_ZENOH_TLS_PRIVATE_KEY: /etc/fly0/pki/cloud-a.key
    volumes:
      - ${FLY0_PKI:-./pki}/ca.pem:/etc/fly0/pki/ca.pem:ro
      - ${FLY0_PKI:-./pki}/cloud-a.pem:/etc/fly0/pki/cloud-a.pem:ro
      - ${FLY0_PKI:-./pki}/cloud-a.key:/etc/fly0/pki/cloud-a.key:ro
    ports: ["9464:9464/tcp"]

  cloud-b:
    <<: *cloud
    environment:
      <<: *cloud-env
      FLY0_REPLICA: cloud-b
      FLY0_ZENOH_TLS_CERTIFICATE: /etc/fly0/pki/cloud-b.pem
      FLY0_ZENOH_TLS_PRIVATE_KEY: /etc/fly0/pki/cloud-b.key
    volumes:
      - ${FLY0_PKI:-./pki}/ca.pem:/etc/fly0/pki/ca.pem:ro
      - ${FLY0_PKI:-./pki}/cloud-b.pem:/etc/fly0/pki/cloud-b.pem:ro
      - ${FLY0_PKI:-./pki}/cloud-b.key:/etc/fly0/pki/cloud-b.key:ro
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

# txrobot with two simulated Loomo robot nodes; see docs/deployment.md.
#
#   docker compose up -d            (or Debian's docker-compose 1.29: docker-compose up -d)
#
# Compose specification: no `version:` key. Every setting comes from the
# environment (or an .env file next to this one); the defaults need none.
#
# Robot secrets: the Thrift robot port authenticates every robot node. Create
# robot-secrets.json next to this file once (a JSON object robot -> secret):
#
#   python3 -c 'import json, secrets; print(json.dumps({r: secrets.token_urlsafe(32) for r in ("loomo-1", "loomo-2")}))' > robot-secrets.json
#
# (or TXROBOT_ROBOT_SECRETS_FILE=PATH); see docs/deployment.md.
#
# Database: the gateway keeps its state in the postgres service's database
# (TXROBOT_DATABASE_URL). Its password is TXROBOT_DB_PASSWORD, default
# `txrobot`: set your own in the environment or .env before the first start
# (postgres sets it once, when it creates the volume).
#
# The profile `distributed` (docs/deployment.md, "The distributed profile") runs the
# same system as `txrobot serve` processes on a NATS bus instead: nats, a scheduler
# service with two replicas (leader and standby), two gateways (each with the API and a
# Thrift robot port), two twin-evaluation workers (evaluation), two language model workers
# (llm) and two simulated Loomos (node-1, node-2). The default services have no profile, so
# Compose would start them as well: name the profile's services, and run one
# deployment at a time (they share the database, the state volume and the host ports):
#
#   docker compose --profile distributed up -d nats scheduler gateway-1 gateway-2 evaluation llm node-1 node-2
#   docker compose --profile distributed down

x-txrobot-image: &txrobot-image
  # One image for every txrobot service: the gateway by default, `txrobot node`
  # for the robot nodes, `txrobot serve` in the profile `distributed`. Built
  # once; the later builds are cache hits.
  build: .
  image: ${TXROBOT_IMAGE:-txrobot:local}

services:
  txrobot:
    <<: *txrobot-image
    # The image's default command: txrobot up --robots 0 --host 0.0.0.0 --robot-host 0.0.0.0
    environment:
      # Empty: the gateway generates a token once and keeps it in the state volume.
      TXROBOT_TOKEN: ${TXROBOT_TOKEN:-}
      # The robots' secrets ({robot: secret}); the robot port refuses nodes without a valid one.
      TXROBOT_ROBOT_SECRETS: /run/secrets/robot-secrets
      # The store (transactions, triggers, parameters) in the postgres service's database.
      TXROBOT_DATABASE_URL: postgresql://txrobot:${TXROBOT_DB_PASSWORD:-txrobot}@postgres:5432/txrobot
    secrets:
      - robot-secrets
    depends_on:
      postgres:
        condition: service_healthy
    ports:
      # REST API and websocket; e.g. TXROBOT_API_PUBLISH=127.0.0.1:8765 for this host only.
      - "${TXROBOT_API_PUBLISH:-8765}:8765"
      # Thrift RobotGateway for robot nodes outside this project (real Loomos).
      - "${TXROBOT_ROBOT_PUBLISH:-9090}:9090"
    volumes:
      - txrobot-state:/var/lib/txrobot
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8765/health', timeout=4)"
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  loomo-1:
    <<: *txrobot-image
    command: ["txrobot", "node", "--x", "250", "--y", "250"]
    environment: &node-environment
      TXROBOT_ROBOT: loomo-1
      TXROBOT_GATEWAY: txrobot:9090
      TXROBOT_LISTEN: 0.0.0.0:9100
      TXROBOT_ADVERTISE: loomo-1
      TXROBOT_API: http://txrobot:8765
      # The node presents its entry of the secrets file.
      TXROBOT_ROBOT_SECRET_FILE: /run/secrets/robot-secrets
    secrets:
      - robot-secrets
    depends_on:
      txrobot:
        condition: service_healthy
    healthcheck: &node-healthcheck
      # Healthy while the gateway lists this robot as online.
      test:
        - CMD
        - python
        - -c
        - >-
          import json, os, urllib.request;
          robots = json.load(urllib.request.urlopen(os.environ['TXROBOT_API'] + '/robots', timeout=4));
          assert any(r['id'] == os.environ['TXROBOT_ROBOT'] and r['online'] for r in robots)
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  loomo-2:
    <<: *txrobot-image
    command: ["txrobot", "node", "--x", "750", "--y", "750"]
    environment:
      <<: *node-environment
      TXROBOT_ROBOT: loomo-2
      TXROBOT_ADVERTISE: loomo-2
    secrets:
      - robot-secrets
    depends_on:
      txrobot:
        condition: service_healthy
    healthcheck: *node-healthcheck
    restart: unless-stopped

  postgres:
    image: postgres:18
    environment:
      POSTGRES_USER: txrobot
      POSTGRES_DB: txrobot
      # Default `txrobot`; set TXROBOT_DB_PASSWORD before the first start (see the top of this file).
      POSTGRES_PASSWORD: ${TXROBOT_DB_PASSWORD:-txrobot}
    volumes:
      # postgres:18 keeps its data under /var/lib/postgresql/18/docker, so the volume mounts one level up.
      - txrobot-db:/var/lib/postgresql
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "txrobot", "-d", "txrobot"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s
    # Not published: only the gateway reaches it, on the compose network.
    restart: unless-stopped

  # --- profile `distributed`: `txrobot serve` processes on NATS (docs/deployment.md) ---------

  nats:
    image: nats:2.15-alpine
    profiles: [distributed]
    # JetStream on (-js), its store in the txrobot-nats volume, monitoring on 8222 for the check.
    command: ["nats-server", "-js", "-sd", "/data", "-m", "8222"]
    volumes:
      - txrobot-nats:/data
    healthcheck:
      # Healthy once the server and JetStream answer (busybox wget: the alpine image has no curl).
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8222/healthz"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s
    # Not published: the services reach it on the compose network.
    restart: unless-stopped

  scheduler:
    # Leader and standby (the leader lease is a PostgreSQL advisory lock); a deposed leader
    # exits with status 3 and comes back as the standby. The robots connect to the gateways,
    # which stay up across a fail-over; the LLM and chat services generate on the llm workers.
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "serve", "scheduler"]
    deploy:
      replicas: 2
    environment:
      TXROBOT_BUS_URL: nats://nats:4222
      TXROBOT_DATABASE_URL: postgresql://txrobot:${TXROBOT_DB_PASSWORD:-txrobot}@postgres:5432/txrobot
    volumes:
      - txrobot-state:/var/lib/txrobot
    depends_on:
      nats:
        condition: service_healthy
      postgres:
        condition: service_healthy
    healthcheck:
      # No HTTP here: the image's /health check would fail (the gateways' checks ask the leader).
      disable: true
    restart: unless-stopped

  gateway-1:
    # REST, the websocket and the Thrift robot port over the leading scheduler's services. Task
    # results robots report are kept in the database until the scheduler has them.
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "serve", "gateway", "--host", "0.0.0.0", "--robot-host", "0.0.0.0"]
    environment: &gateway-environment
      TXROBOT_BUS_URL: nats://nats:4222
      TXROBOT_DATABASE_URL: postgresql://txrobot:${TXROBOT_DB_PASSWORD:-txrobot}@postgres:5432/txrobot
      # Empty: gateway-1 generates a token once into the state volume, gateway-2 reads it.
      TXROBOT_TOKEN: ${TXROBOT_TOKEN:-}
      TXROBOT_ROBOT_SECRETS: /run/secrets/robot-secrets
    secrets:
      - robot-secrets
    ports:
      # REST API and websocket; the same host port as the default profile's gateway.
      - "${TXROBOT_API_PUBLISH:-8765}:8765"
      # Thrift RobotGateway; the same host port as the default profile's.
      - "${TXROBOT_ROBOT_PUBLISH:-9090}:9090"
    volumes:
      - txrobot-state:/var/lib/txrobot
    depends_on:
      nats:
        condition: service_healthy
      postgres:
        condition: service_healthy
    healthcheck: &gateway-healthcheck
      # Healthy while it answers /health, which asks the leading scheduler over the bus.
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8765/health', timeout=4)"
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s
    restart: unless-stopped

  gateway-2:
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "serve", "gateway", "--host", "0.0.0.0", "--robot-host", "0.0.0.0"]
    environment: *gateway-environment
    secrets:
      - robot-secrets
    ports:
      - "${TXROBOT_API_PUBLISH_2:-8766}:8765"
      - "${TXROBOT_ROBOT_PUBLISH_2:-9091}:9090"
    volumes:
      - txrobot-state:/var/lib/txrobot
    depends_on:
      # After gateway-1: a token it generated is in the state volume before gateway-2 reads it.
      gateway-1:
        condition: service_healthy
    healthcheck: *gateway-healthcheck
    restart: unless-stopped

  evaluation:
    # Twin-evaluation workers in the queue group `evaluation`: each request on
    # `evaluation.evaluate` goes to one of the replicas, against the leading
    # scheduler's world (poses from the bus, resources and locations over rpc.*).
    # They need the bus only: no database, no state, no robot secrets.
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "serve", "evaluation"]
    deploy:
      replicas: 2
    environment:
      TXROBOT_BUS_URL: nats://nats:4222
    depends_on:
      nats:
        condition: service_healthy
    healthcheck:
      # No HTTP here: the image's /health check would fail.
      disable: true
    restart: unless-stopped

  llm:
    # Language model workers in the queue group `llm`: the leading scheduler's LLM and chat
    # services generate on them (rpc.generation.*), each call on one replica. The embedded
    # model (llama.cpp) from the image; the bus only: no database, state or secrets.
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "serve", "llm"]
    deploy:
      replicas: 2
    environment:
      TXROBOT_BUS_URL: nats://nats:4222
    depends_on:
      nats:
        condition: service_healthy
    healthcheck:
      # No HTTP here: the image's /health check would fail.
      disable: true
    restart: unless-stopped

  node-1:
    # The simulated Loomo loomo-1: registered at gateway-1's robot port, gateway-2's when that fails.
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "node", "--x", "250", "--y", "250"]
    environment:
      <<: *node-environment
      TXROBOT_GATEWAY: gateway-1:9090,gateway-2:9090
      TXROBOT_ADVERTISE: node-1
      TXROBOT_API: http://gateway-1:8765
    secrets:
      - robot-secrets
    depends_on:
      gateway-1:
        condition: service_healthy
    healthcheck: *node-healthcheck
    restart: unless-stopped

  node-2:
    <<: *txrobot-image
    profiles: [distributed]
    command: ["txrobot", "node", "--x", "750", "--y", "750"]
    environment:
      <<: *node-environment
      TXROBOT_ROBOT: loomo-2
      TXROBOT_GATEWAY: gateway-2:9090,gateway-1:9090
      TXROBOT_ADVERTISE: node-2
      TXROBOT_API: http://gateway-2:8765
    secrets:
      - robot-secrets
    depends_on:
      gateway-2:
        condition: service_healthy
    healthcheck: *node-healthcheck
    restart: unless-stopped

volumes:
  txrobot-state:
  txrobot-db:
  # The distributed profile's NATS JetStream store.
  txrobot-nats:

secrets:
  robot-secrets:
    file: ${TXROBOT_ROBOT_SECRETS_FILE:-./robot-secrets.json}

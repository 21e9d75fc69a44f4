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

x-txrobot-image: &txrobot-image
  # One image for all three services: the gateway by default, `txrobot node`
  # for the robot nodes. Built once; the later builds are cache hits.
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

volumes:
  txrobot-state:
  txrobot-db:

secrets:
  robot-secrets:
    file: ${TXROBOT_ROBOT_SECRETS_FILE:-./robot-secrets.json}

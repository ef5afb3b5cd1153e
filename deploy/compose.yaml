# The whole controller on one machine or a swarm, every node in its own container, all
# talking through the router (zenoh clients; deploy/zenoh-client.json5 connects to
# tcp/router:7447). One image (deploy/Containerfile), the node chosen by its command.
#   podman compose -f deploy/compose.yaml up --build     (or docker compose)
#   dashboard: http://localhost:8800 (the write token is printed in its log)
# Health: `wmm status` through the router must list the service's own node.
name: wmm-vdc

x-wmm: &wmm
  image: wmm-vdc:latest
  build:
    context: ..
    dockerfile: deploy/Containerfile
  restart: unless-stopped
  init: true
  depends_on:
    router:
      condition: service_healthy

x-health: &health
  interval: 5s
  timeout: 15s
  retries: 5
  start_period: 30s

services:
  router:
    image: wmm-vdc:latest
    build:
      context: ..
      dockerfile: deploy/Containerfile
    restart: unless-stopped
    init: true
    command: ["router", "--config", "deploy/zenoh-router.json5"]
    ports: ["7447:7447"]
    healthcheck:
      # the router answers a client session (no node needs to be up for it to be healthy)
      test: ["CMD-SHELL", "! wmm status --connect tcp/localhost:7447 --zenoh-mode client --timeout 0.5 2>&1 | grep -q 'cannot join'"]
      <<: *health

  plant:
    <<: *wmm
    command: ["service", "plant", "--config", "deploy/zenoh-client.json5", "--pace", "1"]
    healthcheck:
      test: ["CMD-SHELL", "wmm status --connect tcp/router:7447 --zenoh-mode client --json | grep -q '\"plant\"'"]
      <<: *health

  platform:
    <<: *wmm
    command: ["service", "platform", "--config", "deploy/zenoh-client.json5"]
    healthcheck:
      test: ["CMD-SHELL", "wmm status --connect tcp/router:7447 --zenoh-mode client --json | grep -q '\"platform\"'"]
      <<: *health

  arm:
    <<: *wmm
    command: ["service", "arm", "--config", "deploy/zenoh-client.json5"]
    healthcheck:
      test: ["CMD-SHELL", "wmm status --connect tcp/router:7447 --zenoh-mode client --json | grep -q '\"arm\"'"]
      <<: *health

  admittance:
    <<: *wmm
    command: ["service", "admittance", "--config", "deploy/zenoh-client.json5"]
    healthcheck:
      test: ["CMD-SHELL", "wmm status --connect tcp/router:7447 --zenoh-mode client --json | grep -q '\"admittance\"'"]
      <<: *health

  dashboard:
    <<: *wmm
    command: ["service", "dashboard", "--connect", "tcp/router:7447", "--host", "0.0.0.0"]
    ports: ["8800:8800", "8801:8801"]
    healthcheck:
      # the dashboard's own HTTP API answers, and the plant it shows is live
      test: ["CMD-SHELL", "python -c \"import urllib.request; urllib.request.urlopen('http://127.0.0.1:8800/', timeout=5)\" && wmm status --connect tcp/router:7447 --zenoh-mode client >/dev/null"]
      <<: *health

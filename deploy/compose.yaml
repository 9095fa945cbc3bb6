# Lab deployment: two replicas of pdc-gains sharing one PostgreSQL and one signing key.
#
#   export PDC_GAINS_DB_PASSWORD=$(openssl rand -hex 16)
#   install -m 600 -o 10001 /dev/null deploy/api-token
#   echo "alice $(openssl rand -hex 32)" >> deploy/api-token     # one `name token` line per writer
#   cp lab.crt deploy/tls.crt                                    # the lab's certificate chain
#   install -m 600 -o 10001 lab.key deploy/tls.key               # and its key
#   docker compose -f deploy/compose.yaml up -d --build
#
# The same layout as tests/replicas (which run it with real processes and a real PostgreSQL):
# each replica has a data dir of its own (/data, an anonymous volume of the image), the key
# directory is one volume mounted read-only at /data/keys in every replica and written only by
# `keys-init` (once) and by an operator's `keys rotate`, and every replica gets the same token
# file and the same TLS pair (`docker compose kill -s HUP replica-a replica-b` reloads both).
# It has not been pulled and run where it was written (no container runtime there).
name: pdc-gains-lab

x-replica: &replica
  build: ..
  image: pdc-gains:lab
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
    keys-init:
      condition: service_completed_successfully
  environment:
    PDC_GAINS_DATABASE_URL: postgres://pdc:${PDC_GAINS_DB_PASSWORD:?set PDC_GAINS_DB_PASSWORD}@postgres:5432/pdc_gains
    PDC_GAINS_API_TOKEN_FILE: /run/secrets/api-token
    PDC_GAINS_TLS_CERT: /run/secrets/tls.crt
    PDC_GAINS_TLS_KEY: /run/secrets/tls.key
  command: ["serve", "--listen", "0.0.0.0:8080", "--data-dir", "/data"]
  volumes:
    - keys:/data/keys:ro
  secrets:
    - api-token
    - tls.crt
    - tls.key
  # Liveness (the image's own check is the same): the process answers. Put a load balancer in
  # front that routes on GET /readyz (503 while PostgreSQL is unreachable).
  healthcheck:
    test: ["CMD", "pdc-gains", "healthcheck", "--addr", "127.0.0.1:8080"]
    interval: 10s
    timeout: 5s
    start_period: 10s
    retries: 3

services:
  postgres:
    image: postgres:15-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_USER: pdc
      POSTGRES_PASSWORD: ${PDC_GAINS_DB_PASSWORD:?set PDC_GAINS_DB_PASSWORD}
      POSTGRES_DB: pdc_gains
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pdc -d pdc_gains"]
      interval: 5s
      timeout: 5s
      retries: 12

  # Creates the shared signing key once (replicas on PostgreSQL never generate one), owned by
  # the image's user and readable by it only.
  keys-init:
    image: pdc-gains:lab
    build: ..
    user: "0"
    entrypoint: ["sh", "-c"]
    command:
      - >-
        { ls /data/keys/key-*.pem >/dev/null 2>&1 || pdc-gains keys rotate --data-dir /data; }
        && chown -R 10001 /data/keys && chmod 700 /data/keys
    volumes:
      - keys:/data/keys
    restart: "no"

  replica-a:
    <<: *replica
    ports:
      - "8081:8080"

  replica-b:
    <<: *replica
    ports:
      - "8082:8080"

volumes:
  pgdata:
  keys:

secrets:
  api-token:
    file: ./api-token
  tls.crt:
    file: ./tls.crt
  tls.key:
    file: ./tls.key

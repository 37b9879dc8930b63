# PostgreSQL, the server and workers:  docker compose up -d --scale worker=4   (or: podman compose ...)
# The first admin key:                  docker compose exec server cat /data/admin.key
# What the jail keeps in a worker:      docker compose exec worker encore doctor
# LIBERO's workers (their own image):   docker compose --profile libero up -d --scale worker-libero=2
# The server migrates the database and loads the catalog; workers start once it answers its health check.
# Workers run as uid 10001 under the engine's default seccomp profile; the README's jail table says which
# layers that keeps and what to add for more. scripts/container-test runs the same deployment and tests it.
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: encore
      POSTGRES_PASSWORD: encore
      POSTGRES_DB: encore
    volumes: [postgres:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U encore -d encore"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  server:
    build: {context: ., target: encore}
    image: encore:latest
    command: ["serve", "--workers", "0"]
    environment: &encore
      ENCORE_DATABASE_URL: postgresql+psycopg://encore:encore@postgres:5432/encore
      ENCORE_DATA_DIR: /data
    volumes: [data:/data]
    ports: ["8000:8000"]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=3)"]
      interval: 5s
      timeout: 5s
      retries: 60
      start_period: 10s
    depends_on:
      postgres: {condition: service_healthy}
    restart: unless-stopped

  worker:  # no name or port of its own: --scale worker=N
    build: {context: ., target: encore}
    image: encore:latest
    command: ["worker"]
    environment: *encore
    volumes: [data:/data]  # the blob store (frames, videos, packs) is shared with the server
    depends_on:
      server: {condition: service_healthy}
    stop_grace_period: 15s  # a worker hands its running episode back within 10 s of SIGTERM
    restart: unless-stopped

  worker-libero:
    profiles: [libero]
    build: {context: ., target: libero}
    image: encore-libero:latest
    command: ["worker"]
    environment: *encore
    volumes: [data:/data]
    depends_on:
      server: {condition: service_healthy}
    stop_grace_period: 15s
    restart: unless-stopped

volumes:
  postgres: {}
  data: {}

# docker compose up --scale worker=4
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: encore
      POSTGRES_PASSWORD: encore
      POSTGRES_DB: encore
    volumes: [postgres:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U encore"]
      interval: 2s
      retries: 30

  server:
    build: .
    command: ["serve", "--workers", "0"]
    environment: &encore
      ENCORE_DATABASE_URL: postgresql+psycopg://encore:encore@postgres:5432/encore
      ENCORE_DATA_DIR: /data
    volumes: [data:/data]
    ports: ["8000:8000"]
    depends_on:
      postgres: {condition: service_healthy}

  worker:
    build: .
    command: ["worker"]
    environment: *encore
    volumes: [data:/data]
    depends_on: [server]
    restart: on-failure  # until the server has migrated the database

volumes:
  postgres: {}
  data: {}

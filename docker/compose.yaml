# subcal with PostgreSQL: docker compose -f docker/compose.yaml up --build
# Set SUBCAL_API_TOKEN (and POSTGRES_PASSWORD) in the environment or an .env file.
# POSTGRES_IMAGE, SUBCAL_IMAGE, SUBCAL_PORT, POSTGRES_HOST and POSTGRES_PORT default to the official image,
# a local build, 8000 and the db service on 5432; `make docker-check` sets them for its stand-ins.
services:
  db:
    image: ${POSTGRES_IMAGE:-postgres:16}
    environment:
      POSTGRES_USER: subcal
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-subcal}
      POSTGRES_DB: subcal
      PGPORT: ${POSTGRES_PORT:-5432}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U subcal"]
      interval: 2s
      retries: 30

  api:
    image: ${SUBCAL_IMAGE:-subcal}
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      SUBCAL_DATABASE_URL: postgresql+psycopg://subcal:${POSTGRES_PASSWORD:-subcal}@${POSTGRES_HOST:-db}:${POSTGRES_PORT:-5432}/subcal
      SUBCAL_API_TOKEN: ${SUBCAL_API_TOKEN:?set SUBCAL_API_TOKEN}
      SUBCAL_WORKERS: "2"
      SUBCAL_PORT: ${SUBCAL_PORT:-8000}
    ports:
      - "127.0.0.1:${SUBCAL_PORT:-8000}:${SUBCAL_PORT:-8000}"
    volumes:
      - data:/data
    depends_on:
      db:
        condition: service_healthy

  worker:
    image: ${SUBCAL_IMAGE:-subcal}
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["subcal", "worker"]
    environment:
      SUBCAL_DATABASE_URL: postgresql+psycopg://subcal:${POSTGRES_PASSWORD:-subcal}@${POSTGRES_HOST:-db}:${POSTGRES_PORT:-5432}/subcal
      SUBCAL_WORKERS: "2"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      disable: true

volumes:
  pgdata:
  data:

# subcal with PostgreSQL: docker compose -f docker/compose.yaml up --build
# Set SUBCAL_API_TOKEN (and POSTGRES_PASSWORD) in the environment or an .env file.
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: subcal
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-subcal}
      POSTGRES_DB: subcal
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U subcal"]
      interval: 5s
      retries: 10

  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      SUBCAL_DATABASE_URL: postgresql+psycopg://subcal:${POSTGRES_PASSWORD:-subcal}@db:5432/subcal
      SUBCAL_API_TOKEN: ${SUBCAL_API_TOKEN:?set SUBCAL_API_TOKEN}
      SUBCAL_WORKERS: "2"
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - data:/data
    depends_on:
      db:
        condition: service_healthy

  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["subcal", "worker"]
    environment:
      SUBCAL_DATABASE_URL: postgresql+psycopg://subcal:${POSTGRES_PASSWORD:-subcal}@db:5432/subcal
      SUBCAL_WORKERS: "2"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      disable: true

volumes:
  pgdata:
  data:

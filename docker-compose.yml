# Armature on several containers: API, one worker per queue, Redis broker, PostgreSQL job
# records, and a shared artifact volume. `docker compose up --build`; API on :8000.
# Validated in CI with: check-jsonschema --builtin-schema vendor.compose-spec docker-compose.yml

x-armature-env: &armature-env
  ARMATURE_DATA_DIR: /var/lib/armature
  ARMATURE_DATABASE_URL: postgresql://armature:armature@postgres:5432/armature
  ARMATURE_BROKER_URL: redis://redis:6379/0
  ARMATURE_STORAGE: local
  ARMATURE_STORAGE_DIR: /var/lib/armature/artifacts
  ARMATURE_WORKER_THREADS: "1"

x-armature-service: &armature-service
  build:
    context: .
    dockerfile: Dockerfile
  image: armature:latest
  environment: *armature-env
  volumes:
    - artifacts:/var/lib/armature
  restart: unless-stopped
  depends_on:
    redis:
      condition: service_healthy
    postgres:
      condition: service_healthy

services:
  api:
    <<: *armature-service
    command: ["armature", "serve", "--no-worker", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3).status == 200 else 1)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s

  worker-mesh:
    <<: *armature-service
    command: ["armature", "worker", "--queues", "mesh", "--concurrency", "2"]
    stop_grace_period: 60s
    healthcheck:
      test: ["CMD-SHELL", "celery -A workers.tasks:celery_app inspect ping -d celery@$$HOSTNAME --timeout 5 || exit 1"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 30s
    depends_on:
      redis:
        condition: service_healthy
      postgres:
        condition: service_healthy
      api:
        condition: service_healthy

  worker-motion:
    <<: *armature-service
    command: ["armature", "worker", "--queues", "motion", "--concurrency", "2"]
    stop_grace_period: 60s
    healthcheck:
      test: ["CMD-SHELL", "celery -A workers.tasks:celery_app inspect ping -d celery@$$HOSTNAME --timeout 5 || exit 1"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 30s
    depends_on:
      redis:
        condition: service_healthy
      postgres:
        condition: service_healthy
      api:
        condition: service_healthy

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: armature
      POSTGRES_PASSWORD: armature
      POSTGRES_DB: armature
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U armature -d armature"]
      interval: 5s
      timeout: 3s
      retries: 10

volumes:
  artifacts:
  redis-data:
  postgres-data:

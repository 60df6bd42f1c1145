# sonorepro for a site: PostgreSQL, Redis, the clinical server and one training worker.
#
#   docker compose up -d --build
#   docker compose exec server sonorepro users create --username admin --role admin   # password from stdin
#
# The server is the only process that talks to the robot: run exactly one `server`. Scale training with
# `docker compose up -d --scale worker=N`. The data volume holds the blobs (recordings, models) and the
# generated secret; back it up together with the database.
name: sonorepro

x-sonorepro-env: &sonorepro-env
  SONOREPRO_ENVIRONMENT: production
  SONOREPRO_DATA_DIR: /data
  SONOREPRO_DATABASE_URL: postgresql://sonorepro:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@postgres:5432/sonorepro
  SONOREPRO_QUEUE: redis
  SONOREPRO_REDIS_URL: redis://redis:6379/0
  SONOREPRO_HARDWARE: ${SONOREPRO_HARDWARE:-sim}
  # Cookies are Secure: put the server behind the hospital's TLS-terminating reverse proxy.
  SONOREPRO_COOKIE_SECURE: "true"
  SONOREPRO_FRONTEND_DIST: /app/frontend/dist

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_DB: sonorepro
      POSTGRES_USER: sonorepro
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U sonorepro -d sonorepro"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    restart: unless-stopped
    # Redis only carries wake-ups (the job table in PostgreSQL is the truth), so no persistence is needed.
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  server:
    build: .
    image: sonorepro:latest
    restart: unless-stopped
    command: ["sonorepro", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *sonorepro-env
    # Scans run their 500 Hz control loop in a process of their own under real-time scheduling (docs/SERVER.md,
    # "Scans run in their own process"): these limits let the server's unprivileged user ask for SCHED_FIFO up
    # to priority 99 and niceness down to -10 (20 - 30). Without them scans run at normal priority, with a warning.
    ulimits:
      rtprio: 99
      nice: 30
    volumes:
      - sonorepro-data:/data
    ports:
      - "127.0.0.1:8000:8000"   # reach it through the reverse proxy, not from the network directly
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"]
      interval: 10s
      timeout: 5s
      retries: 10

  worker:
    image: sonorepro:latest
    restart: unless-stopped
    command: ["sonorepro", "worker"]
    environment: *sonorepro-env
    volumes:
      - sonorepro-data:/data   # the same blob store as the server: workers read demonstrations, write models
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}
      server: {condition: service_started}

volumes:
  postgres-data:
  sonorepro-data:

# motionsynth as separate services: Redis, the API, and workers that scale out.
#
#   export REDIS_PASSWORD=$(openssl rand -hex 24)   # required; URL-safe characters only
#   export MOTIONSYNTH_API_KEYS=key1,key2            # optional; unset runs the API open
#   docker compose up -d --scale worker=4
#   curl -s localhost:8000/readyz
#
# The commands are the ones the tests run (tests/service/test_compose.py checks it).
services:
  redis:
    image: redis:7-alpine
    # AOF: queued jobs survive a crash of Redis (RDB snapshots alone lost them in a probe);
    # noeviction with a maxmemory: a full Redis refuses new work (the API answers 503) rather
    # than drop queued jobs; without a maxmemory, noeviction never refuses anything.
    # A password: whoever can write to this Redis can make a worker run jobs, so only the
    # API and the workers, which get it in REDIS_URL, may.
    # maxmemory and the result TTL fit each other (python bench/store_bench.py, README):
    #   a synthesis keeps ~6.6 MB per 1024 planar_rr starts of 10 locations for its TTL
    #   (about 1.5 kB per start + 0.35 kB per start and location; traces capped at 100
    #   points), the largest one allowed (500,000 starts x locations) about 190 MB.
    #   The API admits new work below 80 % of maxmemory: 0.8 x 1 GB = 819 MB of results,
    #   ~124 such syntheses per TTL (7 days, MOTIONSYNTH_RESULT_TTL): ~17 a day. For more,
    #   keep rate x TTL x footprint <= 0.8 x maxmemory (a TTL of 1 day: ~124 a day).
    #   The other 20 %, 205 MB, is the room of accepted syntheses still writing: one of the
    #   largest, or ~30 of 1024 starts, whose writes wait (never fail) when it runs out.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--maxmemory", "${REDIS_MAXMEMORY:-1gb}", "--maxmemory-policy", "noeviction", "--requirepass", "${REDIS_PASSWORD:?set REDIS_PASSWORD}"]
    environment:
      REDISCLI_AUTH: ${REDIS_PASSWORD:?set REDIS_PASSWORD}  # for the healthcheck's redis-cli
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    build: .
    image: motionsynth:latest
    command: ["motionsynth", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      REDIS_URL: redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD}@redis:6379/0
      MOTIONSYNTH_CORS_ORIGINS: ${MOTIONSYNTH_CORS_ORIGINS:-}
      MOTIONSYNTH_API_KEYS: ${MOTIONSYNTH_API_KEYS:-}
    ports:
      - "8000:8000"
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  worker:
    # No ports and no container_name, so that `--scale worker=N` can run N of them; each is
    # named after its container's hostname and pid.
    image: motionsynth:latest
    build: .
    command: ["motionsynth", "worker"]
    environment:
      REDIS_URL: redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD}@redis:6379/0
    depends_on:
      redis:
        condition: service_healthy
    # On SIGTERM a worker finishes its current start and hands the rest of its chunk back.
    # The grace period covers a whole chunk even so: the longest of the shipped examples
    # (planar_4r, 8 starts, its dyad pool included) took 76 s on one core of a loaded machine
    # (bench/chunk_bench.py), within the 1800 s job timeout (MOTIONSYNTH_JOB_TIMEOUT) by far.
    stop_grace_period: 180s
    restart: unless-stopped

volumes:
  redis-data:

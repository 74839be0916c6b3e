# motionsynth as separate services: Redis, the API, and workers that scale out.
#
# Secrets are files (Docker secrets), never environment values or command lines, which
# `docker inspect` shows to anyone who may run it:
#
#   mkdir -p secrets && chmod 700 secrets        # private on the host; the files inside are
#   openssl rand -hex 24 > secrets/redis_api_password      # read by the containers' users,
#   openssl rand -hex 24 > secrets/redis_worker_password   # so 0644 inside a 0700 directory
#   openssl rand -hex 24 > secrets/api_keys                # one API key a line
#   chmod 644 secrets/*
#   docker compose up -d --scale worker=4
#   curl -s localhost:8000/readyz
#
# Safe by default: the API requires keys (MOTIONSYNTH_OPEN=0) and refuses to start without
# any. To run it open on purpose, leave secrets/api_keys empty and set MOTIONSYNTH_OPEN=1.
# The API and the workers are Redis users of their own (deploy/redis/users.acl), neither of
# which may administer Redis. tests/service/test_compose.py checks this file, and
# tests/service/test_redis_acl.py runs deploy/redis/ with the real API and workers.

x-logging: &logging
  # Rotated: a chatty worker cannot fill the disk (5 files of 10 MB per container).
  driver: json-file
  options:
    max-size: "10m"
    max-file: "5"

x-app: &app
  build: .
  image: motionsynth:0.1.0  # the version in pyproject.toml
  logging: *logging
  restart: unless-stopped
  # Nothing in the API or a worker needs a capability or a setuid binary.
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  depends_on:
    redis:
      condition: service_healthy

services:
  redis:
    image: redis:7.2.5-alpine
    # deploy/redis/start.sh renders the ACL users with their password hashes from the
    # secrets, then hands over to the image's entrypoint, which drops root for redis-server.
    # AOF: queued jobs survive a crash of Redis (RDB snapshots alone lost them in a probe);
    # noeviction with a maxmemory: a full Redis refuses new work (the API answers 503) rather
    # than drop queued jobs; without a maxmemory, noeviction never refuses anything.
    # maxmemory and the result TTL fit each other (python bench/store_bench.py, README):
    #   a synthesis keeps ~4.9 MB per 1024 planar_rr starts of 10 locations for its TTL
    #   (about 2.7 kB per start + 0.2 kB per start and location; traces capped at 100
    #   points), the largest one allowed (500,000 starts x locations, 4096 starts) about
    #   115 MB. The API admits new work below 80 % of maxmemory: 0.8 x 1 GB = 819 MB of
    #   results, ~167 syntheses of 1024 starts per TTL (7 days, MOTIONSYNTH_RESULT_TTL):
    #   ~24 a day. For more, keep rate x TTL x footprint <= 0.8 x maxmemory (a TTL of 1
    #   day: ~167 a day). The other 20 %, 205 MB, is the room of accepted syntheses still
    #   writing: one of the largest, or ~40 of 1024 starts, whose writes wait (never fail)
    #   when it runs out.
    command: ["sh", "/usr/local/etc/redis/start.sh", "--appendonly", "yes", "--appendfsync", "everysec", "--maxmemory", "${REDIS_MAXMEMORY:-1gb}", "--maxmemory-policy", "noeviction"]
    secrets: [redis_api_password, redis_worker_password]
    volumes:
      - redis-data:/data
      - ./deploy/redis/start.sh:/usr/local/etc/redis/start.sh:ro
      - ./deploy/redis/users.acl:/usr/local/etc/redis/users.acl:ro
    healthcheck:
      # redis-cli exits 0 on an error reply (NOAUTH, LOADING, ...): only a PONG is healthy.
      # The healthcheck user may PING and nothing else, so it needs no secret.
      test: ["CMD-SHELL", "redis-cli --no-auth-warning --user healthcheck --pass healthcheck ping | grep -qx PONG"]
      interval: 5s
      timeout: 3s
      retries: 10
    deploy:
      resources:
        # Above the maxmemory: the AOF rewrite forks, and copies pages written meanwhile.
        limits: {cpus: "1", memory: "${REDIS_MEMORY_LIMIT:-1536m}", pids: 64}
    logging: *logging
    restart: unless-stopped

  api:
    <<: *app
    command: ["motionsynth", "serve", "--host", "0.0.0.0", "--port", "8000"]
    secrets: [redis_api_password, api_keys]
    environment:
      REDIS_URL: redis://api@redis:6379/0
      REDIS_PASSWORD_FILE: /run/secrets/redis_api_password
      MOTIONSYNTH_API_KEYS_FILE: /run/secrets/api_keys
      MOTIONSYNTH_OPEN: ${MOTIONSYNTH_OPEN:-0}
      MOTIONSYNTH_CORS_ORIGINS: ${MOTIONSYNTH_CORS_ORIGINS:-}
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
    deploy:
      resources:
        # Evaluations, pictures and motions run the solver in the API, two at a time
        # (service/limits.py SOLVER_SLOTS), a few hundred MB each (bench/memory_bench.py).
        limits: {cpus: "1", memory: 2g, pids: 256}

  worker:
    # No ports and no container_name, so that `--scale worker=N` can run N of them; each is
    # named after its container's hostname and pid.
    <<: *app
    command: ["motionsynth", "worker"]
    secrets: [redis_worker_password]
    environment:
      REDIS_URL: redis://worker@redis:6379/0
      REDIS_PASSWORD_FILE: /run/secrets/redis_worker_password
    healthcheck:
      # Healthy while rq keeps this container's worker registered: the registration expires
      # when its heartbeats stop (worker/health.py).
      test: ["CMD", "python", "-m", "worker.health"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 120s  # the first worker of an image loads the compiled kernels
    # On SIGTERM a worker finishes its current start and hands the rest of its chunk back.
    # The grace period covers a whole chunk even so: the longest of the shipped examples
    # (planar_4r, 8 starts, its dyad pool included) took 76 s on one core of a loaded machine
    # (bench/chunk_bench.py), within the 1800 s job timeout (MOTIONSYNTH_JOB_TIMEOUT) by far.
    stop_grace_period: 180s
    deploy:
      resources:
        # One core per worker (scale out for more); memory above the 4096 MiB of address
        # space one job may take (MOTIONSYNTH_WORKER_MEMORY_MB), whose resident part is less.
        limits: {cpus: "1", memory: 4g, pids: 64}

secrets:
  redis_api_password:
    file: ./secrets/redis_api_password
  redis_worker_password:
    file: ./secrets/redis_worker_password
  api_keys:
    file: ./secrets/api_keys

volumes:
  redis-data:

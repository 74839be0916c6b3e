# The image of the api and worker services of docker-compose.yml.
# Pinned: the Python the constraints were resolved and tested with.
FROM python:3.11.7-slim-bookworm
WORKDIR /app
COPY pyproject.toml README.md constraints.txt ./
COPY solver ./solver
COPY service ./service
COPY worker ./worker
COPY examples ./examples
# The known-good versions of every dependency (constraints.txt), not whatever is newest today.
RUN pip install --no-cache-dir -c constraints.txt .
# numba compiles the solver's kernels into its cache here, once, not in the first request.
RUN python -c "from solver.kernels import warm_kernels; print(f'kernels compiled in {warm_kernels():.1f} s')"
# The API and the workers need no privilege: they run as an unprivileged user.
RUN useradd --system --uid 10001 --no-create-home --home-dir /app motionsynth
USER motionsynth
EXPOSE 8000
# Without REDIS_URL this is the embedded mode (fakeredis store, no redis-server in the image).
CMD ["motionsynth", "serve", "--host", "0.0.0.0"]

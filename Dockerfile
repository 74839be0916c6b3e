# The image of the api and worker services of docker-compose.yml.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY solver ./solver
COPY service ./service
COPY worker ./worker
COPY examples ./examples
RUN pip install --no-cache-dir .
# numba compiles the solver's kernels into its cache here, once, not in the first request.
RUN python -c "from solver.kernels import warm_kernels; print(f'kernels compiled in {warm_kernels():.1f} s')"
# The API and the workers need no privilege: they run as an unprivileged user.
RUN useradd --system --uid 10001 --no-create-home --home-dir /app motionsynth
USER motionsynth
EXPOSE 8000
# Without REDIS_URL this is the embedded mode (fakeredis store, no redis-server in the image).
CMD ["motionsynth", "serve", "--host", "0.0.0.0"]

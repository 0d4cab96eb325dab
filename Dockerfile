# swarmlab serve in a slim image: REST API + dashboard on 8000, 3D viewer on 8080.
#   docker build -t swarmlab .
#   docker run -p 8000:8000 -p 8080:8080 -v swarmlab-data:/data swarmlab
# The server listens on every interface of the container, so it is never open: it takes the
# presenter's token from SWARMLAB_API_TOKEN (docker run -e SWARMLAB_API_TOKEN=...) or generates
# one and prints the presenter's and the audience's links (docker logs); open them with the
# host's address, e.g. http://localhost:8080/?token=...
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/opt/swarmlab/numba-cache \
    SWARMLAB_DB_PATH=/data/swarmlab-runs.sqlite3

WORKDIR /app
# OpenMP runtime: the simulation kernels' threads (sim/parallel.py)
RUN apt-get update -qq \
    && apt-get install -y -qq --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml README.md ./
COPY sim ./sim
COPY server ./server
COPY presets ./presets
COPY web ./web
# The kernels are compiled at build time (`swarmlab warm`, about 90 s on 2 cores) into the
# image's numba cache, so that a container starts at once. numba keys its cache by CPU model:
# on a host whose processor differs from the build machine's, the first use compiles once more,
# into the same folder, which the server's user owns.
RUN pip install . \
    && swarmlab warm \
    && useradd --create-home --uid 10001 swarmlab \
    && mkdir -p /data \
    && chown swarmlab /data \
    && chown -R swarmlab "$NUMBA_CACHE_DIR"

USER swarmlab
VOLUME ["/data"]
EXPOSE 8000 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"]
CMD ["swarmlab", "serve", "--host", "0.0.0.0"]

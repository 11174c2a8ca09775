# The sweep service: API plus embedded worker processes, database on a volume.
#   docker build -t slosh .
#   docker run -p 8000:8000 -v slosh-data:/data slosh
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /opt/slosh
# Every dependency at the exact version and hash of the lock (made by pip-compile from
# pyproject.toml; README, "Docker", says how to regenerate it), so that an image rebuilt
# later computes the same numbers; then the package alone, its dependencies already there.
COPY requirements.lock ./
RUN pip install --require-hashes -r requirements.lock
COPY pyproject.toml README.md* ./
COPY slosh ./slosh
RUN pip install --no-deps . \
    && pip check \
    && useradd --create-home --uid 10001 --shell /usr/sbin/nologin slosh \
    && mkdir -p /data \
    && chown slosh:slosh /data

USER slosh
# numba's compiled fast engine is cached in the image, built once here as the user that
# runs it (a visible step: about two minutes on two cores), so workers load it in a
# fraction of a second instead of compiling it each.
ENV NUMBA_CACHE_DIR=/home/slosh/numba-cache
RUN slosh warm-up
WORKDIR /data
ENV SLOSH_HOST=0.0.0.0 \
    SLOSH_PORT=8000 \
    SLOSH_DB=/data/slosh.db
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/v1/health', timeout=3)"]
# SIGTERM (docker stop) shuts down gracefully: workers finish or release their runs.
STOPSIGNAL SIGTERM
CMD ["slosh", "serve"]

# subcal service image: slim Python, non-root user, data volume, health check.
# Build from the repository root: docker build -f docker/Dockerfile -t subcal .
# PYTHON_IMAGE: the official image by default; `make docker-check` passes its stand-in (no registry here).
ARG PYTHON_IMAGE=python:3.11-slim
FROM ${PYTHON_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    OPENBLAS_NUM_THREADS=1 \
    SUBCAL_DATA_DIR=/data \
    SUBCAL_HOST=0.0.0.0 \
    SUBCAL_PORT=8000

RUN groupadd --system --gid 10001 subcal \
    && useradd --system --uid 10001 --gid subcal --home-dir /app --shell /usr/sbin/nologin subcal

WORKDIR /app
COPY pyproject.toml README.md LICENSE ./
COPY kinematics ./kinematics
COPY factors ./factors
COPY app ./app
COPY benchmarks ./benchmarks
RUN pip install --no-cache-dir . \
    && mkdir -p /data \
    && chown subcal:subcal /data

USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request, sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:%s/health' % os.environ.get('SUBCAL_PORT', '8000'), timeout=4).status == 200 else 1)"]

# The same start-up command the tests run: subcal serve on SUBCAL_HOST:SUBCAL_PORT (all interfaces, 8000).
CMD ["subcal", "serve"]

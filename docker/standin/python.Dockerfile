# A stand-in for the official python:3.11-slim image, for `make docker-check` where no registry is
# reachable: Debian's Python 3.11 in a virtual environment at /usr/local/python, first on PATH, so that
# `python`, `pip` and installed console scripts behave as in the official image.
ARG BASE_IMAGE=subcal-debian-base
FROM ${BASE_IMAGE}
# Debian stable's own versions: the stand-in is rebuilt from the cached base, never pinned to a point release
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/* \
    && python3 -m venv /usr/local/python \
    && /usr/local/python/bin/pip install --no-cache-dir --upgrade pip
ENV PATH=/usr/local/python/bin:$PATH
CMD ["python3"]

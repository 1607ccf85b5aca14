# A stand-in for the official postgres image, for `make docker-check` where no registry is reachable:
# Debian's PostgreSQL 15 with an entry point that honours POSTGRES_USER, POSTGRES_PASSWORD, POSTGRES_DB,
# PGDATA and PGPORT as the official image does (a UTF-8 cluster unless POSTGRES_INITDB_ENCODING says
# otherwise; the check also makes a SQL_ASCII one, which the service must refuse).
ARG BASE_IMAGE=subcal-debian-base
FROM ${BASE_IMAGE}
# Debian stable's own versions: the stand-in is rebuilt from the cached base, never pinned to a point release
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends postgresql-15 \
    && rm -rf /var/lib/apt/lists/*
COPY docker/standin/postgres-entrypoint.sh /usr/local/bin/postgres-entrypoint
ENV PATH=/usr/lib/postgresql/15/bin:$PATH PGDATA=/var/lib/postgresql/data
VOLUME ["/var/lib/postgresql/data"]
ENTRYPOINT ["/usr/local/bin/postgres-entrypoint"]

#!/usr/bin/env bash
# make docker-check: build docker/Dockerfile and run it, with no registry reachable.
#
# A private dockerd (its own data root, exec root, socket and pid file; no iptables, no default bridge;
# builds and containers on the host network) runs the image built on stand-ins of the official bases:
# a Debian bookworm made by debootstrap from the mirror apt already uses (cached as a tarball), with the
# host's extra CA certificates so pip works through this machine's TLS proxy, then Python and PostgreSQL
# images built on it (docker/standin/). The check: non-root, /health, the HEALTHCHECK turns healthy,
# 401 without the token, data survive a restart and a new container on the same volume, SIGTERM stops
# it within 10 s; compose's API and worker come up on the PostgreSQL stand-in and keep data across
# down/up; a SQL_ASCII database is refused with a clear message. Everything it started is stopped and
# removed at the end, the daemon by its own pid file.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

CACHE=${SUBCAL_DOCKER_CACHE:-/var/cache/subcal-docker}
WORK=$(mktemp -d /tmp/subcal-docker-check.XXXXXX)
SOCK="$WORK/docker.sock"
PIDFILE="$WORK/dockerd.pid"
SUITE=bookworm
MIRROR=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
MIRROR=${MIRROR:-http://deb.debian.org/debian}
TOKEN=docker-check-token-0123456789
NAME=subcal-check-$$
start_s=$(date +%s)
BRIDGES=""

say() { echo "docker-check [$(($(date +%s) - start_s)) s]: $*"; }
dk() { docker -H "unix://$SOCK" "$@"; }
compose() { DOCKER_HOST="unix://$SOCK" docker-compose -p "$NAME" -f docker/compose.yaml "$@"; }
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
fail() { say "FAILED: $*"; exit 1; }

cleanup() {
    set +e
    if [ -S "$SOCK" ]; then
        compose down -v --remove-orphans >/dev/null 2>&1
        ids=$(dk ps -aq)
        [ -n "$ids" ] && dk rm -f $ids >/dev/null 2>&1
    fi
    if [ -f "$PIDFILE" ]; then
        pid=$(cat "$PIDFILE")
        kill "$pid" 2>/dev/null
        for _ in $(seq 1 30); do kill -0 "$pid" 2>/dev/null || break; sleep 1; done
        kill -9 "$pid" 2>/dev/null
    fi
    # whatever the daemon left: mounts under its roots, bridges of its networks (br-<network id>)
    grep " $WORK" /proc/mounts | awk '{print $2}' | sort -r | xargs -r -n1 umount -l 2>/dev/null
    for bridge in $BRIDGES; do ip link delete "$bridge" 2>/dev/null; done
    rm -rf "$WORK"
}
trap cleanup EXIT

need=()
command -v dockerd >/dev/null || need+=(docker.io)
command -v debootstrap >/dev/null || need+=(debootstrap)
command -v docker-compose >/dev/null || need+=(docker-compose)
if [ ${#need[@]} -gt 0 ]; then
    say "installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq "${need[@]}" >/dev/null
fi

say "starting a private dockerd in $WORK"
dockerd --data-root "$WORK/data" --exec-root "$WORK/exec" --pidfile "$PIDFILE" -H "unix://$SOCK" \
    --iptables=false --ip-forward=false --ip-masq=false --bridge=none >"$WORK/dockerd.log" 2>&1 &
for _ in $(seq 1 60); do dk info >/dev/null 2>&1 && break; sleep 1; done
dk info >/dev/null 2>&1 || { tail -20 "$WORK/dockerd.log"; fail "dockerd did not start"; }

# --- the base: debootstrap once, then the cached tarball -------------------------------------------------
tarball="$CACHE/debian-$SUITE-minbase.tar"
if [ ! -s "$tarball" ]; then
    say "debootstrap $SUITE from $MIRROR (cached in $tarball for later runs)"
    mkdir -p "$CACHE"
    rootfs="$WORK/rootfs"
    debootstrap --variant=minbase --include=ca-certificates "$SUITE" "$rootfs" "$MIRROR" >"$WORK/debootstrap.log" 2>&1 \
        || { tail -20 "$WORK/debootstrap.log"; fail "debootstrap"; }
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
    tar -C "$rootfs" -cf "$tarball.part" . && mv "$tarball.part" "$tarball"
    rm -rf "$rootfs"
fi
say "importing the base and adding this machine's CA certificates"
dk import "$tarball" subcal-debian-raw >/dev/null
certs="$WORK/certs"
mkdir -p "$certs"
echo "FROM subcal-debian-raw" >"$certs/Dockerfile"
if ls /usr/local/share/ca-certificates/*.crt >/dev/null 2>&1; then
    cp /usr/local/share/ca-certificates/*.crt "$certs/"
    printf 'COPY *.crt /usr/local/share/ca-certificates/\nRUN update-ca-certificates >/dev/null\n' >>"$certs/Dockerfile"
fi
dk build -q --network host -t subcal-debian-base "$certs" >"$WORK/build.log" 2>&1 || { tail -20 "$WORK/build.log"; fail "base image"; }

say "building the Python and PostgreSQL stand-ins"
for standin in python postgres; do
    dk build -q --network host -t "subcal-$standin-standin" -f "docker/standin/$standin.Dockerfile" . \
        >"$WORK/build.log" 2>&1 || { tail -20 "$WORK/build.log"; fail "$standin stand-in"; }
done

say "building docker/Dockerfile on the stand-in"
dk build --network host --build-arg PYTHON_IMAGE=subcal-python-standin -f docker/Dockerfile -t subcal:check . \
    >"$WORK/build.log" 2>&1 || { tail -30 "$WORK/build.log"; fail "docker build"; }

# --- the image alone ---------------------------------------------------------------------------------------
port=$(free_port)
url="http://127.0.0.1:$port"
run_service() {
    dk run -d --name "$1" --network host -e SUBCAL_PORT="$port" -e SUBCAL_API_TOKEN="$TOKEN" -e SUBCAL_WORKERS=1 \
        --health-interval 2s --health-start-period 120s -v "$NAME-data:/data" subcal:check >/dev/null
}
wait_health() {
    for _ in $(seq 1 240); do curl -fsS "$url/health" >/dev/null 2>&1 && return 0; sleep 0.5; done
    dk logs "$1" 2>&1 | tail -20
    fail "$1: /health did not answer"
}
say "running the image on port $port"
run_service "$NAME-a"
wait_health "$NAME-a"
uid=$(dk exec "$NAME-a" id -u)
[ "$uid" != 0 ] || fail "the container runs as root"
for _ in $(seq 1 120); do
    state=$(dk inspect -f '{{.State.Health.Status}}' "$NAME-a")
    [ "$state" = healthy ] && break
    sleep 1
done
[ "$state" = healthy ] || fail "HEALTHCHECK says $state"
code=$(curl -s -o /dev/null -w '%{http_code}' "$url/v1/actuators")
[ "$code" = 401 ] || fail "no token: $code, not 401"
created=$(curl -fsS -H "Authorization: Bearer $TOKEN" -H 'content-type: application/json' \
    -d '{"name": "docker-check", "geometry": "paper"}' "$url/v1/actuators")
actuator=$(echo "$created" | python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])')
count() { curl -fsS -H "Authorization: Bearer $TOKEN" "$url/v1/actuators" | python3 -c 'import json, sys; print(len(json.load(sys.stdin)))'; }
dk restart -t 10 "$NAME-a" >/dev/null
wait_health "$NAME-a"
[ "$(count)" = 1 ] || fail "data lost across a restart"
t0=$(date +%s)
dk stop -t 10 "$NAME-a" >/dev/null
stopped_s=$(($(date +%s) - t0))
exit_code=$(dk inspect -f '{{.State.ExitCode}}' "$NAME-a")
[ "$stopped_s" -lt 10 ] || fail "SIGTERM took ${stopped_s} s (killed at 10 s)"
say "uid $uid, healthy, 401, restart kept the actuator, SIGTERM stopped it in ${stopped_s} s (exit $exit_code)"
dk rm "$NAME-a" >/dev/null
run_service "$NAME-b"
wait_health "$NAME-b"
[ "$(count)" = 1 ] || fail "a new container on the same volume lost the data"
curl -fsS -H "Authorization: Bearer $TOKEN" "$url/v1/actuators/$actuator" >/dev/null || fail "actuator $actuator"
dk rm -f "$NAME-b" >/dev/null
say "a new container on the same volume kept the data"

# --- compose: API and worker on PostgreSQL -------------------------------------------------------------------
export SUBCAL_PORT=$port SUBCAL_API_TOKEN=$TOKEN SUBCAL_IMAGE=subcal:check POSTGRES_IMAGE=subcal-postgres-standin
POSTGRES_PORT=5432  # inside compose's own network (its bridge: no iptables needed between containers)
say "compose up (API published on 127.0.0.1:$port, PostgreSQL stand-in on compose's network)"
compose up -d --no-build >"$WORK/compose.log" 2>&1 || { tail -20 "$WORK/compose.log"; fail "compose up"; }
BRIDGES="$BRIDGES $(dk network ls -q --filter "name=$NAME" | sed 's/^/br-/' | cut -c1-15)"
for _ in $(seq 1 240); do curl -fsS "$url/health" >/dev/null 2>&1 && break; sleep 0.5; done
curl -fsS "$url/health" | grep -q '"database":"ok"' || { compose logs --tail 30; fail "the API has no database"; }
curl -fsS -H "Authorization: Bearer $TOKEN" -H 'content-type: application/json' \
    -d '{"name": "compose-check", "geometry": "paper"}' "$url/v1/actuators" >/dev/null
compose ps | grep -q worker || fail "no worker"
worker_state=$(dk inspect -f '{{.State.Status}}' "$(compose ps -q worker)")
[ "$worker_state" = running ] || fail "the worker is $worker_state"
in_db() { dk exec "$(compose ps -q db)" psql -qtA -U subcal -p "$POSTGRES_PORT" subcal -c "$1"; }
[ "$(in_db 'SELECT count(*) FROM actuators')" = 1 ] || fail "the actuator is not in the PostgreSQL database"
compose down >/dev/null 2>&1
compose up -d --no-build >>"$WORK/compose.log" 2>&1
for _ in $(seq 1 240); do curl -fsS "$url/health" >/dev/null 2>&1 && break; sleep 0.5; done
[ "$(count)" = 1 ] || fail "compose down/up lost the data"
compose down -v >/dev/null 2>&1
say "compose: API and worker on PostgreSQL, data kept across down/up"

# --- a SQL_ASCII database is refused with a clear message ---------------------------------------------------
pg_port=$(free_port)
dk run -d --name "$NAME-ascii" --network host -e POSTGRES_USER=subcal -e POSTGRES_PASSWORD=subcal \
    -e POSTGRES_DB=subcal -e PGPORT="$pg_port" -e POSTGRES_INITDB_ENCODING=SQL_ASCII subcal-postgres-standin >/dev/null
for _ in $(seq 1 60); do dk exec "$NAME-ascii" pg_isready -q -p "$pg_port" && break; sleep 1; done
set +e
message=$(dk run --rm --network host -e SUBCAL_DATABASE_URL="postgresql+psycopg://subcal:subcal@127.0.0.1:$pg_port/subcal" \
    -e SUBCAL_API_TOKEN="$TOKEN" -e SUBCAL_PORT="$(free_port)" subcal:check 2>&1)
rc=$?
set -e
dk rm -f "$NAME-ascii" >/dev/null
[ "$rc" != 0 ] || fail "the service started on a SQL_ASCII database"
echo "$message" | grep -q "SQL_ASCII" || { echo "$message" | tail -5; fail "no clear message about SQL_ASCII"; }
echo "$message" | grep -q Traceback && fail "a traceback instead of a message"
say "a SQL_ASCII database is refused: $(echo "$message" | grep SQL_ASCII | tail -1 | cut -c1-160)"
say "passed in $(($(date +%s) - start_s)) s"

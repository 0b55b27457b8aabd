#!/usr/bin/env bash
# A private PostgreSQL server on this machine, for the tests: its own data
# folder and socket in DIR, reachable only through that socket (no TCP port,
# socket mode 0700, so no other local user can connect), trust
# authentication for its one role `xfer`; nothing of a system cluster is
# used or touched. Installs Debian's package when no server binaries are
# found. PostgreSQL refuses to run as root, so as root the server runs as the
# `postgres` user, which must be able to reach DIR: DIR and the folder it is
# in are opened to traversal (o+x), and anything further up must already be
# (a folder under /tmp is). Stops exactly the server it started (pg_ctl with
# DIR's own data folder and pid file).
#   scripts/postgres_server.sh install      installs the package if missing
#   scripts/postgres_server.sh start DIR    (again after stop: restarts that server) prints `export DATABASE_URL=postgres://xfer@localhost/xfer?host=DIR`
#   scripts/postgres_server.sh stop DIR
set -euo pipefail
cmd="${1:?install, start or stop}"
dir="${2:-}"
[ "$cmd" = install ] || [ -n "$dir" ] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }

bindir() {
  local d
  for d in /usr/lib/postgresql/*/bin; do
    [ -x "$d/initdb" ] && { echo "$d"; return; }
  done
  command -v initdb >/dev/null && dirname "$(command -v initdb)"
}

install() {
  if [ -z "$(bindir)" ]; then
    echo "xfer: installing Debian's PostgreSQL server for the store tests (apt-get)" >&2
    local sudo_=""; [ "$(id -u)" = 0 ] || sudo_="sudo"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq --no-install-recommends postgresql >/dev/null
  fi
}

# Runs a server command as the user that owns the data (postgres when we are root).
as_owner() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

case "$cmd" in
install)
  install
  ;;
start)
  install
  bin="$(bindir)"
  mkdir -p "$dir"
  dir="$(cd "$dir" && pwd)"
  if [ "$(id -u)" = 0 ]; then
    chmod o+x "$dir" "$(dirname "$dir")"
    chown postgres "$dir"
    runuser -u postgres -- test -x "$dir" \
      || { echo "postgres_server.sh: the postgres user cannot reach $dir; use a folder under /tmp" >&2; exit 1; }
  fi
  # A folder that already holds a server's data starts that server again (a restart).
  fresh=1
  [ -f "$dir/data/PG_VERSION" ] && fresh=0
  if [ "$fresh" = 1 ]; then
    as_owner "$bin/initdb" -D "$dir/data" -U xfer --auth=trust --encoding=UTF8 >"$dir/initdb.log" 2>&1 \
      || { cat "$dir/initdb.log" >&2; exit 1; }
  fi
  as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 30 \
    -o "-c listen_addresses='' -c unix_socket_directories='$dir' -c unix_socket_permissions=0700 -c fsync=off" start >/dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
  # From here on a failure stops the server again.
  trap 'as_owner "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null 2>&1 || true' ERR
  [ "$fresh" = 0 ] || as_owner "$bin/createdb" -h "$dir" -U xfer xfer
  trap - ERR
  echo "export DATABASE_URL=postgres://xfer@localhost/xfer?host=$dir"
  ;;
stop)
  bin="$(bindir)"
  dir="$(cd "$dir" && pwd)"
  if [ -f "$dir/data/postmaster.pid" ]; then
    as_owner "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null || true
  fi
  ;;
*)
  echo "usage: $0 install|start DIR|stop DIR" >&2; exit 2
  ;;
esac

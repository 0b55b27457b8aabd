#!/usr/bin/env bash
# A private PostgreSQL server on this machine, for the tests: its own data
# folder, port and socket in DIR, trust authentication on 127.0.0.1 only;
# nothing of a system cluster is used or touched. Installs Debian's package
# when no server binaries are found. PostgreSQL refuses to run as root, so
# as root the server runs as the `postgres` user, which must be able to reach
# DIR (the script makes DIR and its parent folders up to /tmp readable).
# Stops exactly the server it started (pg_ctl with DIR's own pid file).
#   scripts/postgres_server.sh install      installs the package if missing
#   scripts/postgres_server.sh start DIR    prints `export DATABASE_URL=postgres://xfer@127.0.0.1:PORT/xfer`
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

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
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
    # The postgres user must traverse every folder above DIR.
    d="$dir"
    while [ "$d" != / ]; do chmod o+x "$d" 2>/dev/null || true; d="$(dirname "$d")"; done
    chown postgres "$dir"
  fi
  port=$(free_port)
  as_owner "$bin/initdb" -D "$dir/data" -U xfer --auth=trust --encoding=UTF8 >"$dir/initdb.log" 2>&1 \
    || { cat "$dir/initdb.log" >&2; exit 1; }
  as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 30 \
    -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c fsync=off" start >/dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
  as_owner "$bin/createdb" -h 127.0.0.1 -p "$port" -U xfer xfer
  echo "$port" > "$dir/port"
  echo "export DATABASE_URL=postgres://xfer@127.0.0.1:$port/xfer"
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

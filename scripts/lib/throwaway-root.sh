# A throwaway Debian 12 root for the checks that must start from a bare system
# (scripts/fresh-debian-check, scripts/deb-check). Sourced, not run. The caller sets `name` (its
# own name, for messages) before sourcing, and may set `keep=1` to leave the root in place.
# Provides: say, now_s, took, root_require_host, root_create, root_prepare, in_root, root_pids,
# root_await_link, root_check_link, root_stop_station,
# and an EXIT trap that stops everything running in the root, unmounts it and removes it (also on
# failure). `station_pgid`, when set, is the process group stopped first.
#   MIRROR=http://deb.debian.org/debian  the Debian mirror

say() { echo "$name: $*"; }
now_s() { printf '%s' "$EPOCHREALTIME"; }
# seconds between two $EPOCHREALTIME stamps, one decimal
took() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

mirror=${MIRROR:-http://deb.debian.org/debian}
keep=${keep:-0}
station_pgid=""
dir=""
log=""
mounts=(proc sys dev dev/pts)

# Root, and the host tools the root is made and entered with.
root_require_host() {
  [[ $(id -u) -eq 0 ]] || { echo "$name: expected to run as root (debootstrap, mount, chroot), got uid $(id -u)" >&2; exit 1; }
  local tool
  for tool in debootstrap curl mount umount chroot "$@"; do
    command -v "$tool" >/dev/null || { echo "$name: needs '$tool' on this machine (apt-get install debootstrap curl)" >&2; exit 1; }
  done
}

# Every process whose root is the throwaway root: all started by the caller.
root_pids() {
  local p
  [[ -n "$dir" ]] || return 0
  for p in /proc/[0-9]*; do
    [[ "$(readlink "$p/root" 2>/dev/null)" == "$dir" ]] && echo "${p#/proc/}"
  done
  return 0
}

root_cleanup() {
  local rc=$?
  set +e
  if [[ -n "$station_pgid" ]]; then kill -TERM -- "-$station_pgid" 2>/dev/null; fi
  # A stopped station disarms first; give it a few seconds, then make sure nothing is left.
  for _ in $(seq 1 50); do [[ -z "$(root_pids)" ]] && break; sleep 0.1; done
  for p in $(root_pids); do kill -KILL "$p" 2>/dev/null; done
  [[ -n "$dir" ]] || exit "$rc"
  local i
  for ((i = ${#mounts[@]} - 1; i >= 0; i--)); do
    if mountpoint -q "$dir/${mounts[i]}"; then
      umount "$dir/${mounts[i]}" || umount -l "$dir/${mounts[i]}"
    fi
  done
  if findmnt -rn -o TARGET | grep -q "^$dir"; then
    say "still mounted under $dir, not removing it:"; findmnt -rn -o TARGET | grep "^$dir"
  elif ((keep)); then
    say "kept the root at $dir (log $log)"
  else
    rm -rf --one-file-system "$dir"
    say "removed the root $dir (log kept: $log)"
  fi
  exit "$rc"
}
trap root_cleanup EXIT
trap 'exit 130' INT TERM

# A minbase bookworm root in a new directory under /var/tmp (sets dir and log).
root_create() {
  dir=$(mktemp -d "/var/tmp/telearm-$1.XXXXXX")
  chmod 755 "$dir"  # it becomes / in there: apt's _apt user has to get in
  log=$dir.log
  debootstrap --variant=minbase bookworm "$dir" "$mirror" >"$log" 2>&1 \
    || { tail -20 "$log"; say "debootstrap failed (log $log)"; exit 1; }
}

# What a chroot needs, as usual: /proc, /sys, /dev, /dev/pts, the host's resolver and CA
# certificates, no daemons starting, and the bookworm sources with updates and security.
root_prepare() {
  local m
  for m in "${mounts[@]}"; do mount --bind "/$m" "$dir/$m"; done
  cp -L /etc/resolv.conf "$dir/etc/resolv.conf"
  # This machine's CA bundle, and its local CAs so that the root's own ca-certificates package
  # keeps them when it regenerates the bundle.
  mkdir -p "$dir/etc/ssl/certs" "$dir/usr/local/share/ca-certificates"
  cp -L /etc/ssl/certs/ca-certificates.crt "$dir/etc/ssl/certs/ca-certificates.crt"
  if compgen -G '/usr/local/share/ca-certificates/*.crt' >/dev/null; then
    cp -L /usr/local/share/ca-certificates/*.crt "$dir/usr/local/share/ca-certificates/"
  fi
  printf '#!/bin/sh\nexit 101\n' >"$dir/usr/sbin/policy-rc.d"
  chmod +x "$dir/usr/sbin/policy-rc.d"
  cat >"$dir/etc/apt/sources.list" <<SOURCES
deb $mirror bookworm main
deb $mirror bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
SOURCES
}

in_root() {
  # A clean environment, as on a fresh machine; NODE_EXTRA_CA_CERTS so that npm (Node's own CA
  # list) trusts what this machine's bundle trusts, e.g. a TLS-intercepting proxy's CA.
  chroot "$dir" /usr/bin/env -i HOME=/root LANG=C.UTF-8 TERM=dumb \
    PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    NODE_EXTRA_CA_CERTS=/etc/ssl/certs/ca-certificates.crt \
    ${http_proxy:+http_proxy=$http_proxy} ${https_proxy:+https_proxy=$https_proxy} \
    ${no_proxy:+no_proxy=$no_proxy} "$@"
}

# Waits until the station whose output goes to OUT (its process group: station_pgid) prints its
# link and the link answers 200, for at most DEADLINE_S seconds; sets `link`. Exits naming WHAT
# when the station ends first or the deadline passes. The page it answered is in $dir.index.html.
root_await_link() {
  local out=$1 deadline_s=$2 what=$3 code=""
  link=""
  local deadline=$((SECONDS + deadline_s))
  while ((SECONDS < deadline)); do
    link=$(grep -o -m 1 'http://127\.0\.0\.1:[0-9]*/?token=[0-9A-Za-z_-]*' "$out" || true)
    if [[ -n "$link" ]]; then
      code=$(curl -s -o "$dir.index.html" -w '%{http_code}' --max-time 5 "$link" || true)
      [[ "$code" == 200 ]] && return 0
    fi
    if ! kill -0 "$station_pgid" 2>/dev/null; then
      sed 's/^[0-9.]* //' "$out" | tail -30; say "$what ended before its link answered (output $out)"; exit 1
    fi
    sleep 0.2
  done
  sed 's/^[0-9.]* //' "$out" | tail -30
  say "expected $what to print a link answering 200 within ${deadline_s} s, got link '${link}' answering '${code:-nothing}'"; exit 1
}

# The page root_await_link got is the UI (a <title>), and the link without its token is refused.
root_check_link() {
  grep -q '<title>' "$dir.index.html" \
    || { say "expected the link to serve the UI's index.html (a <title>), got $(head -c 200 "$dir.index.html")"; exit 1; }
  rm -f "$dir.index.html"
  local no_token
  no_token=$(curl -s -o /dev/null -w '%{http_code}' --max-time 5 "${link%%\?*}" || true)
  [[ "$no_token" == 401 ]] || { say "expected the station to refuse a request without its token (401), got '$no_token'"; exit 1; }
}

# Stops the station's process group with SIGTERM (it disarms first) and waits up to 10 s until
# nothing runs in the root.
root_stop_station() {
  kill -TERM -- "-$station_pgid" 2>/dev/null || true
  for _ in $(seq 1 100); do [[ -z "$(root_pids)" ]] && break; sleep 0.1; done
  [[ -z "$(root_pids)" ]] || { say "expected the station to stop within 10 s of SIGTERM, still running: $(root_pids)"; exit 1; }
  station_pgid=""
}

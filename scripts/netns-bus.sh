#!/usr/bin/env bash
# A private network namespace whose loopback carries python-can's udp_multicast bus.
#   scripts/netns-bus.sh up [NAME] [--netem "ARGS"] [--loss PCT]   create it (default NAME: hilbench);
#                                       idempotent; optionally with netem or kernel loss (below)
#   scripts/netns-bus.sh down [NAME]   delete it
#   scripts/netns-bus.sh exec NAME CMD...   run CMD inside it
#   scripts/netns-bus.sh netem NAME ARGS...  Linux's tc netem on the namespace's lo, e.g.
#                                       netem hilbench loss 1%   |   netem hilbench delay 1ms 0.5ms
#                                       netem hilbench off       (removes it)
#   scripts/netns-bus.sh loss NAME PCT  kernel loss without netem: nftables drops PCT % of the
#                                       multicast packets at random (numgen random) on their way in
#                                       (dropped on the way out, the sender's send() would fail with
#                                       EPERM: not a silent loss); loss NAME off
#   scripts/netns-bus.sh stats NAME     what the kernel dropped: tc -s qdisc and the nft counter
# Multicast stays on that namespace's lo: nothing reaches the host's interfaces. Needs root.
# netem and the nft loss are the non-deterministic alternative to the bench's own fault layer
# (hil/faults.py, docs/faults.md): they act on every packet on lo, so on both directions (the
# drive's and the host's frames) and on the lockstep handshake too. netem needs a kernel with
# CONFIG_NET_SCH_NETEM (module sch_netem); without it `netem` exits 3 and says so.
set -euo pipefail
action=${1:-up}
name=${2:-hilbench}

netem_missing() {   # why netem cannot work here (empty when it may)
  local cfg
  if [ -r /proc/config.gz ]; then
    cfg=$(zcat /proc/config.gz | grep -E '^(# )?CONFIG_NET_SCH_NETEM[ =]' || true)
    case "$cfg" in
      *"is not set"*) echo "this kernel ($(uname -r)) is built without netem: $cfg"; return ;;
    esac
  fi
  if ! modprobe -q sch_netem 2>/dev/null && [ ! -d "/sys/module/sch_netem" ] && [ -z "${cfg:-}" ]; then
    echo "sch_netem cannot be loaded (modprobe sch_netem failed; no /lib/modules/$(uname -r)?)"
  fi
}

netem() {   # netem NAME ARGS... | netem NAME off
  shift 2 || true
  [ $# -ge 1 ] || { echo "usage: $0 netem NAME ARGS... | off" >&2; exit 2; }
  if [ "$1" = off ]; then
    ip netns exec "$name" tc qdisc del dev lo root 2>/dev/null || true
    return
  fi
  command -v tc >/dev/null || { echo "$0: tc (iproute2) is not installed" >&2; exit 3; }
  modprobe -q sch_netem 2>/dev/null || true
  if ! err=$(ip netns exec "$name" tc qdisc replace dev lo root netem "$@" 2>&1); then
    why=$(netem_missing)
    echo "$0: tc qdisc replace dev lo root netem $*: ${err}${why:+ ($why)}" >&2
    exit 3
  fi
}

loss() {   # loss NAME PCT | loss NAME off
  local pct=${3:-}
  [ -n "$pct" ] || { echo "usage: $0 loss NAME PCT | off" >&2; exit 2; }
  command -v nft >/dev/null || { echo "$0: nft (nftables) is not installed (apt-get install nftables)" >&2; exit 3; }
  ip netns exec "$name" nft delete table inet hilbench_loss 2>/dev/null || true
  [ "$pct" = off ] && return
  pct=${pct%\%}
  # per ten thousand: 1 -> 100, 0.1 -> 10, 5 -> 500
  local per10k
  per10k=$(awk -v p="$pct" 'BEGIN { if (p !~ /^[0-9]*\.?[0-9]+$/ || p > 100) exit 1; printf "%d", p * 100 + 0.5 }') \
    || { echo "$0: loss: PCT must be a number 0..100, got $pct" >&2; exit 2; }
  ip netns exec "$name" nft -f - <<EOF
table inet hilbench_loss {
  chain in {
    type filter hook input priority 0; policy accept;
    ip daddr 224.0.0.0/4 numgen random mod 10000 < $per10k counter drop
  }
}
EOF
}

case "$action" in
  up)
    ip netns list | grep -qw "$name" || ip netns add "$name"
    ip -n "$name" link set lo up
    ip -n "$name" link set lo multicast on
    ip -n "$name" route replace 224.0.0.0/4 dev lo
    shift 2 || shift $#
    while [ $# -gt 0 ]; do
      case "$1" in
        --netem) [ $# -ge 2 ] || { echo "$0: --netem needs its ARGS (quoted)" >&2; exit 2; }
                 # shellcheck disable=SC2086  # the quoted netem arguments, split on purpose
                 netem netem "$name" $2; shift 2 ;;
        --loss) [ $# -ge 2 ] || { echo "$0: --loss needs PCT" >&2; exit 2; }
                loss loss "$name" "$2"; shift 2 ;;
        *) echo "$0: up: unknown option $1" >&2; exit 2 ;;
      esac
    done
    ;;
  down)
    ip netns list | grep -qw "$name" && ip netns delete "$name" || true
    ;;
  exec)
    shift 2
    exec ip netns exec "$name" "$@"
    ;;
  netem)
    netem "$@"
    ;;
  loss)
    loss "$@"
    ;;
  stats)
    ip netns exec "$name" tc -s qdisc show dev lo
    ip netns exec "$name" nft list table inet hilbench_loss 2>/dev/null || true
    ;;
  *)
    echo "usage: $0 up [NAME] [--netem \"ARGS\"] [--loss PCT] | down [NAME] | exec NAME CMD... |" \
         "netem NAME ARGS...|off | loss NAME PCT|off | stats NAME" >&2
    exit 2
    ;;
esac

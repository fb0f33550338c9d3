#!/usr/bin/env bash
# K "hosts" on one machine, for the several-hosts tests: host a (the coordinator's) and hosts
# b, c, … each in a network namespace of its own, host a joined to each other host by a veth
# pair of its own (a–b on 10.77.1.0/24, a–c on 10.77.2.0/24, …: host a is 10.77.I.1 facing the
# I-th other host, that host 10.77.I.2), so the other hosts reach host a but not each other.
# Every command run on a host gets a private mount namespace with a fresh tmpfs on /dev/shm, so
# each host has its own iceoryx2 shared memory. Needs root. (`two-hosts.sh` is the K = 2 case
# with its own addresses, 10.77.0.1 and 10.77.0.2.)
#
#   hosts.sh up K [TAG]              creates K hosts (2 ≤ K ≤ 9); prints TAG (default: fresh)
#   hosts.sh addr HOST               the address host a faces HOST with, e.g. `addr c` → 10.77.2.1
#   hosts.sh exec TAG HOST CMD…      runs CMD on HOST (a, b, c, …; one process tree = one
#                                    host's /dev/shm: start everything a host runs from one exec)
#   hosts.sh link TAG HOST up|down   takes the wire between host a and HOST down or up
#   hosts.sh down TAG                removes every namespace of TAG (and the veths with them)
#
# With HOSTS_SHM_LOG=FILE, `exec` runs CMD as a child instead of exec'ing it and, once CMD
# ended, lists what is left in that host's /dev/shm into FILE (empty: nothing left behind); the
# exit status is CMD's.
#
# Names carry TAG (≤ 8 chars of [a-z0-9]) so parallel invocations never collide; `up` removes
# whatever it made if a step fails.
set -euo pipefail

HOSTS=(a b c d e f g h i)

usage() {
    sed -n '2,23p' "$0" >&2
    exit 2
}

check_tag() {
    [[ "$1" =~ ^[a-z0-9]{1,8}$ ]] || {
        echo "hosts: TAG must be 1-8 characters of [a-z0-9], got '$1'" >&2
        exit 2
    }
}

# the index of HOST: a = 0, b = 1, …
index_of() {
    local i
    for i in "${!HOSTS[@]}"; do
        if [[ "${HOSTS[$i]}" == "$1" ]]; then
            echo "$i"
            return
        fi
    done
    echo "hosts: HOST must be one of ${HOSTS[*]}, got '$1'" >&2
    exit 2
}

ns_of() { # TAG HOST
    index_of "$2" >/dev/null
    echo "rsm$1$2"
}

# the veth ends of the wire a–HOST: on a, and on HOST
end_a() { echo "rsm$1$2a"; }
end_h() { echo "rsm$1$2h"; }

down() {
    local tag=$1 ns
    for ns in $(ip netns list | awk '{print $1}' | grep -E "^rsm${tag}[a-i]$" || true); do
        ip netns del "$ns" || true
    done
}

up() {
    local k=$1
    [[ "$k" =~ ^[2-9]$ ]] || {
        echo "hosts: K must be in 2..9, got '$k'" >&2
        exit 2
    }
    local tag=${2:-$(printf '%x%04x' "$$" "$RANDOM" | tail -c 8)}
    check_tag "$tag"
    # a half-made set is removed again
    trap 'down "$tag"' ERR
    local na i h nh
    na=$(ns_of "$tag" a)
    ip netns add "$na"
    ip -n "$na" link set lo up
    for ((i = 1; i < k; i++)); do
        h=${HOSTS[$i]}
        nh=$(ns_of "$tag" "$h")
        ip netns add "$nh"
        ip -n "$nh" link set lo up
        ip link add "$(end_a "$tag" "$h")" netns "$na" type veth peer name "$(end_h "$tag" "$h")" netns "$nh"
        ip -n "$na" addr add "10.77.$i.1/24" dev "$(end_a "$tag" "$h")"
        ip -n "$nh" addr add "10.77.$i.2/24" dev "$(end_h "$tag" "$h")"
        ip -n "$na" link set "$(end_a "$tag" "$h")" up
        ip -n "$nh" link set "$(end_h "$tag" "$h")" up
    done
    trap - ERR
    echo "$tag"
}

addr() { # HOST
    local i
    i=$(index_of "$1")
    [[ "$i" -gt 0 ]] || {
        echo "hosts: addr takes another host than a" >&2
        exit 2
    }
    echo "10.77.$i.1"
}

link() { # TAG HOST up|down
    local tag=$1 h=$2 state=$3
    [[ "$state" == up || "$state" == down ]] || usage
    [[ "$h" != a ]] || usage
    ip -n "$(ns_of "$tag" a)" link set "$(end_a "$tag" "$h")" "$state"
    ip -n "$(ns_of "$tag" "$h")" link set "$(end_h "$tag" "$h")" "$state"
}

run_on() { # TAG HOST CMD…
    local tag=$1 host=$2
    shift 2
    [[ $# -gt 0 ]] || usage
    local ns
    ns=$(ns_of "$tag" "$host")
    if [[ -n "${HOSTS_SHM_LOG:-}" ]]; then
        # the host's /dev/shm vanishes with its mount namespace: look before it does
        exec ip netns exec "$ns" unshare --mount --propagation private \
            sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm || exit 1
                   "$@"; rc=$?
                   (cd /dev/shm && find . -mindepth 1) >"$HOSTS_SHM_LOG"; exit $rc' sh "$@"
    fi
    exec ip netns exec "$ns" unshare --mount --propagation private \
        sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$@"' sh "$@"
}

[[ $# -ge 1 ]] || usage
cmd=$1
shift
case "$cmd" in
up)
    [[ $# -ge 1 && $# -le 2 ]] || usage
    up "$@"
    ;;
addr)
    [[ $# -eq 1 ]] || usage
    addr "$1"
    ;;
down)
    [[ $# -eq 1 ]] || usage
    check_tag "$1"
    down "$1"
    ;;
link)
    [[ $# -eq 3 ]] || usage
    check_tag "$1"
    link "$1" "$2" "$3"
    ;;
exec)
    [[ $# -ge 3 ]] || usage
    check_tag "$1"
    run_on "$@"
    ;;
*) usage ;;
esac

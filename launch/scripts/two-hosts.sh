#!/usr/bin/env bash
# Two "hosts" on one machine, for the multi-host tests: two network namespaces joined by a veth
# pair (host a = 10.77.0.1/24, host b = 10.77.0.2/24), and for every command run on a host a
# private mount namespace with a fresh tmpfs on /dev/shm, so each host has its own iceoryx2
# shared memory (a run's iceoryx2 files all live under /dev/shm: the root /dev/shm/iox2rs/<run>
# and the rs<run>_* objects). Needs root.
#
#   two-hosts.sh up [TAG]           creates the pair; prints TAG (default: a fresh one)
#   two-hosts.sh exec TAG a|b CMD…  runs CMD on host a or b (one process tree = one host's
#                                   /dev/shm: start everything a host runs from one exec)
#   two-hosts.sh link TAG up|down   takes the wire between the hosts down or up (partition)
#   two-hosts.sh down TAG           removes both namespaces (and the veth with them)
#
# With TWO_HOSTS_SHM_LOG=FILE, `exec` runs CMD as a child instead of exec'ing it and, once CMD
# ended, lists what is left in that host's /dev/shm into FILE (empty: nothing left behind);
# the exit status is CMD's.
#
# Names carry TAG (≤ 8 chars of [a-z0-9]) so parallel invocations never collide; `up` removes
# whatever it made if a step fails.
set -euo pipefail

ADDR_A=10.77.0.1
ADDR_B=10.77.0.2

usage() {
    sed -n '2,18p' "$0" >&2
    exit 2
}

check_tag() {
    [[ "$1" =~ ^[a-z0-9]{1,8}$ ]] || {
        echo "two-hosts: TAG must be 1-8 characters of [a-z0-9], got '$1'" >&2
        exit 2
    }
}

ns_of() { # TAG HOST
    case "$2" in
    a) echo "rsh$1a" ;;
    b) echo "rsh$1b" ;;
    *)
        echo "two-hosts: HOST must be a or b, got '$2'" >&2
        exit 2
        ;;
    esac
}

down() {
    local tag=$1
    for h in a b; do
        local ns
        ns=$(ns_of "$tag" "$h")
        if ip netns list | grep -qw "$ns"; then
            ip netns del "$ns" || true
        fi
    done
    ip link del "rsv$1a" 2>/dev/null || true
}

up() {
    local tag=${1:-$(printf '%x%04x' "$$" "$RANDOM" | tail -c 8)}
    check_tag "$tag"
    local na nb
    na=$(ns_of "$tag" a)
    nb=$(ns_of "$tag" b)
    # a half-made pair is removed again
    trap 'down "$tag"' ERR
    ip netns add "$na"
    ip netns add "$nb"
    ip link add "rsv${tag}a" type veth peer name "rsv${tag}b"
    ip link set "rsv${tag}a" netns "$na"
    ip link set "rsv${tag}b" netns "$nb"
    ip -n "$na" addr add "$ADDR_A/24" dev "rsv${tag}a"
    ip -n "$nb" addr add "$ADDR_B/24" dev "rsv${tag}b"
    for ns in "$na" "$nb"; do
        ip -n "$ns" link set lo up
    done
    ip -n "$na" link set "rsv${tag}a" up
    ip -n "$nb" link set "rsv${tag}b" up
    trap - ERR
    echo "$tag"
}

link() { # TAG up|down
    local state=$2
    [[ "$state" == up || "$state" == down ]] || usage
    ip -n "$(ns_of "$1" a)" link set "rsv$1a" "$state"
    ip -n "$(ns_of "$1" b)" link set "rsv$1b" "$state"
}

run_on() { # TAG HOST CMD…
    local tag=$1 host=$2
    shift 2
    [[ $# -gt 0 ]] || usage
    local ns
    ns=$(ns_of "$tag" "$host")
    if [[ -n "${TWO_HOSTS_SHM_LOG:-}" ]]; then
        # the host's /dev/shm vanishes with its mount namespace: look before it does
        exec ip netns exec "$ns" unshare --mount --propagation private \
            sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm || exit 1
                   "$@"; rc=$?
                   (cd /dev/shm && find . -mindepth 1) >"$TWO_HOSTS_SHM_LOG"; exit $rc' sh "$@"
    fi
    exec ip netns exec "$ns" unshare --mount --propagation private \
        sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$@"' sh "$@"
}

[[ $# -ge 1 ]] || usage
cmd=$1
shift
case "$cmd" in
up)
    [[ $# -le 1 ]] || usage
    up "$@"
    ;;
down)
    [[ $# -eq 1 ]] || usage
    check_tag "$1"
    down "$1"
    ;;
link)
    [[ $# -eq 2 ]] || usage
    check_tag "$1"
    link "$1" "$2"
    ;;
exec)
    [[ $# -ge 3 ]] || usage
    check_tag "$1"
    run_on "$@"
    ;;
*) usage ;;
esac

#!/bin/sh
# Install the hoistctl service: service account, unit, configuration, CAN bring-up, enablement.
# POSIX sh, idempotent (a second run changes nothing and says so), every action is printed as "+ ..."
# before it runs; --dry-run prints the same actions and changes nothing. See docs/deployment.md.
#
# usage: systemd/install.sh [--dry-run] [--root DIR] [--can hw|vcan|both|none] [--ip-allow CIDR]...
#                           [--install-app] [--start]
#   --dry-run      print the actions, change nothing
#   --root DIR     install into an offline tree (image, chroot, test); no daemon-reload/start
#   --can MODE     hw: 80-can0.network (default); vcan: 80-vcan0.netdev + .network (HIL bench);
#                  both; none
#   --ip-allow C   allow IP traffic to/from C (telemetry router, monitoring subnet) in a drop-in;
#                  repeatable; without it the unit allows loopback only and an existing drop-in is kept
#   --install-app  (re)build the venv /opt/hoistctl/venv from this source tree (needs the Python package
#                  index or a local wheelhouse via PIP_* variables) and link /usr/local/bin/hoistctl
#   --start        (re)start hoistctl.service after installing
set -eu

SRC_DIR=$(cd "$(dirname "$0")/.." && pwd)
UNIT_SRC="$SRC_DIR/systemd"

DRY_RUN=0
ROOT=
CAN=hw
IP_ALLOW=
INSTALL_APP=0
START=0
CHANGED=0

say() { printf '%s\n' "$*"; }
warn() { printf '! %s\n' "$*" >&2; }
die() { printf 'install.sh: %s\n' "$*" >&2; exit 1; }
run() {
    say "+ $*"
    if [ "$DRY_RUN" -eq 0 ]; then "$@"; fi
}
# systemctl on the target: the running manager, or the offline tree
run_systemctl() {
    if [ -n "$ROOT" ]; then run systemctl "--root=$ROOT" "$@"; else run systemctl "$@"; fi
}
usage() { sed -n '2,17s/^# \{0,1\}//p' "$0"; }

while [ $# -gt 0 ]; do
    case $1 in
        --dry-run) DRY_RUN=1 ;;
        --root) [ $# -ge 2 ] || die "--root needs a directory"; ROOT=$2; shift ;;
        --root=*) ROOT=${1#--root=} ;;
        --can) [ $# -ge 2 ] || die "--can needs hw|vcan|both|none"; CAN=$2; shift ;;
        --can=*) CAN=${1#--can=} ;;
        --ip-allow) [ $# -ge 2 ] || die "--ip-allow needs an address or CIDR"; IP_ALLOW="$IP_ALLOW $2"; shift ;;
        --ip-allow=*) IP_ALLOW="$IP_ALLOW ${1#--ip-allow=}" ;;
        --install-app) INSTALL_APP=1 ;;
        --start) START=1 ;;
        -h|--help) usage; exit 0 ;;
        *) usage >&2; die "unknown argument: $1" ;;
    esac
    shift
done

case $CAN in hw|vcan|both|none) ;; *) die "--can must be hw, vcan, both or none (got '$CAN')" ;; esac
for addr in $IP_ALLOW; do
    case $addr in
        *[!0-9A-Fa-f:./]*|'') die "--ip-allow: '$addr' is not an IPv4/IPv6 address or CIDR" ;;
    esac
done
if [ -n "$ROOT" ]; then
    case $ROOT in /*) ;; *) die "--root must be an absolute path (got '$ROOT')" ;; esac
    [ -d "$ROOT" ] || die "--root $ROOT is not a directory"
    ROOT=${ROOT%/}
    [ "$INSTALL_APP" -eq 0 ] || die "--install-app cannot target --root (a venv is not relocatable)"
    [ "$START" -eq 0 ] || die "--start makes no sense with --root"
fi
IS_ROOT=0
[ "$(id -u)" -eq 0 ] && IS_ROOT=1
if [ "$DRY_RUN" -eq 0 ] && [ -z "$ROOT" ] && [ "$IS_ROOT" -eq 0 ]; then
    die "must run as root (or use --dry-run / --root DIR)"
fi
# Live system with systemd as PID 1 (not a chroot or container build)?
LIVE=0
[ -z "$ROOT" ] && [ -d /run/systemd/system ] && LIVE=1

[ "$DRY_RUN" -eq 1 ] && say "# dry run: printing actions only, nothing is changed"
say "# source $SRC_DIR -> ${ROOT:-/}"

# install_file SRC DEST MODE: copy when absent or different (mode enforced either way).
install_file() {
    if [ -f "$2" ] && cmp -s "$1" "$2"; then
        if [ "$(stat -c %a "$2")" = "${3#0}" ]; then
            say "= $2 (unchanged)"
        else
            run chmod "$3" "$2"; CHANGED=$((CHANGED + 1))
        fi
        return 0
    fi
    [ -d "$(dirname "$2")" ] || run mkdir -p "$(dirname "$2")"
    run install -m "$3" "$1" "$2"
    CHANGED=$((CHANGED + 1))
}

# install_once SRC DEST MODE WHAT: a file a site owns once it exists (never overwritten)
install_once() {
    if [ -e "$2" ]; then
        say "= $2 (exists; $4 is never overwritten)"
        return 0
    fi
    [ -d "$(dirname "$2")" ] || run mkdir -p "$(dirname "$2")"
    run install -m "$3" "$1" "$2"
    CHANGED=$((CHANGED + 1))
}

# install_text DEST MODE TEXT: like install_file for generated content.
install_text() {
    tmp=$(mktemp)
    printf '%s\n' "$3" >"$tmp"
    install_file "$tmp" "$1" "$2"
    rm -f "$tmp"
}

# gid of group hoistctl, in the target tree (empty if it does not exist yet)
hoistctl_gid() {
    if [ -n "$ROOT" ]; then
        [ -f "$ROOT/etc/group" ] && awk -F: '$1 == "hoistctl" { print $3 }' "$ROOT/etc/group"
    else
        getent group hoistctl | cut -d: -f3
    fi
    return 0
}

# 1. service account ------------------------------------------------------------------------------
SYSUSERS="$ROOT/etc/sysusers.d/hoistctl.conf"
install_file "$UNIT_SRC/hoistctl.sysusers" "$SYSUSERS" 0644
if command -v systemd-sysusers >/dev/null 2>&1; then
    if [ -n "$ROOT" ]; then run systemd-sysusers "--root=$ROOT" "$SYSUSERS"; else run systemd-sysusers "$SYSUSERS"; fi
elif [ -n "$ROOT" ]; then
    die "systemd-sysusers is needed to create the user in --root $ROOT"
else
    getent group hoistctl >/dev/null || run groupadd --system hoistctl
    getent passwd hoistctl >/dev/null || run useradd --system --gid hoistctl --no-create-home \
        --home-dir /var/lib/hoistctl --shell /usr/sbin/nologin --comment "Hoist tension controller" hoistctl
fi

# 2. application (optional) -----------------------------------------------------------------------
if [ "$INSTALL_APP" -eq 1 ]; then
    [ -x /opt/hoistctl/venv/bin/python ] || run python3 -m venv /opt/hoistctl/venv
    run /opt/hoistctl/venv/bin/python -m pip install --quiet --upgrade "$SRC_DIR"
    if [ "$(readlink /usr/local/bin/hoistctl 2>/dev/null || true)" != /opt/hoistctl/venv/bin/hoistctl ]; then
        run ln -sfn /opt/hoistctl/venv/bin/hoistctl /usr/local/bin/hoistctl
    fi
elif [ ! -x "$ROOT/usr/local/bin/hoistctl" ]; then
    warn "$ROOT/usr/local/bin/hoistctl is missing: the unit cannot start until the application is installed (--install-app)"
fi

# numba keys each cached kernel by its own source file only: a kernel that inlines a function from
# another file (the fused step calls the driver and MRD models) is not invalidated when that file
# changes, so a deploy must not leave the previous version's compiled kernels behind. The service
# recompiles them before READY=1 (within TimeoutStartSec; docs/deployment.md).
NUMBA_CACHE="$ROOT/var/cache/hoistctl/numba"
if [ -d "$NUMBA_CACHE" ]; then
    run rm -rf "$NUMBA_CACHE"
    CHANGED=$((CHANGED + 1))
fi

# 3. unit, drop-in, documentation ------------------------------------------------------------------
install_file "$UNIT_SRC/hoistctl.service" "$ROOT/etc/systemd/system/hoistctl.service" 0644
if [ -n "$IP_ALLOW" ]; then
    install_text "$ROOT/etc/systemd/system/hoistctl.service.d/50-ip-allow.conf" 0644 \
"# Written by systemd/install.sh --ip-allow: IP peers of the Zenoh telemetry (the unit allows localhost).
[Service]
IPAddressAllow=${IP_ALLOW# }"
fi
if [ -f "$SRC_DIR/docs/deployment.md" ]; then
    install_file "$SRC_DIR/docs/deployment.md" "$ROOT/usr/local/share/doc/hoistctl/deployment.md" 0644
fi

# 4. configuration: installed once, never overwritten; readable by group hoistctl only --------------
CONF="$ROOT/etc/hoistctl/hoist.toml"
install_once "$SRC_DIR/config/hoist.toml" "$CONF" 0640 "site configuration"
# the pre-trip advisory's envelope table beside it ([advisory] table = "envelope/advisory.json", relative to
# the configuration): installed once like the configuration, a site's regenerated table is never overwritten
TABLE="$ROOT/etc/hoistctl/envelope/advisory.json"
install_once "$SRC_DIR/config/envelope/advisory.json" "$TABLE" 0644 "a site's envelope table"
GID=$(hoistctl_gid)
if [ "$IS_ROOT" -eq 0 ]; then
    warn "not root: ownership of $CONF left as is (should be root:hoistctl 0640)"
elif [ -z "$GID" ]; then
    run chown root:hoistctl "$CONF"   # dry run before the group exists
    CHANGED=$((CHANGED + 1))
elif [ ! -e "$CONF" ] || [ "$(stat -c %u:%g "$CONF")" != "0:$GID" ]; then
    run chown "0:$GID" "$CONF"
    CHANGED=$((CHANGED + 1))
fi

# 4b. telemetry site key: made once, never overwritten; root:root 0400 (the unit loads it with
# LoadCredential=; readers use it as hoistctl monitor --auth-key-file /etc/hoistctl/telemetry.key) ------
KEYF="$ROOT/etc/hoistctl/telemetry.key"
if [ -e "$KEYF" ]; then
    say "= $KEYF (exists; the site key is never overwritten)"
else
    [ -d "$ROOT/etc/hoistctl" ] || run mkdir -p "$ROOT/etc/hoistctl"
    say "+ head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \\n' > $KEYF (umask 077)"
    if [ "$DRY_RUN" -eq 0 ]; then
        (umask 077; head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' >"$KEYF")
    fi
    run chmod 0400 "$KEYF"
    if [ "$IS_ROOT" -eq 1 ]; then run chown 0:0 "$KEYF"; fi
    CHANGED=$((CHANGED + 1))
fi

# 5. CAN bring-up through systemd-networkd --------------------------------------------------------
NETDIR="$ROOT/etc/systemd/network"
case $CAN in hw|both) install_file "$UNIT_SRC/80-can0.network" "$NETDIR/80-can0.network" 0644 ;; esac
case $CAN in vcan|both)
    install_file "$UNIT_SRC/80-vcan0.netdev" "$NETDIR/80-vcan0.netdev" 0644
    install_file "$UNIT_SRC/80-vcan0.network" "$NETDIR/80-vcan0.network" 0644 ;;
esac

# 6. enable ---------------------------------------------------------------------------------------
NETWORKD_UNIT=
for d in "$ROOT/usr/lib/systemd/system" "$ROOT/lib/systemd/system"; do
    [ -f "$d/systemd-networkd.service" ] && NETWORKD_UNIT=$d/systemd-networkd.service && break
done
if [ "$LIVE" -eq 1 ]; then run systemctl daemon-reload; fi
run_systemctl enable hoistctl.service
if [ "$CAN" != none ]; then
    if [ -z "$NETWORKD_UNIT" ]; then
        warn "systemd-networkd is not installed in ${ROOT:-/}: bring CAN up another way (docs/deployment.md)"
    else
        run_systemctl enable systemd-networkd.service
        if [ "$LIVE" -eq 1 ]; then
            if systemctl is-active --quiet systemd-networkd.service; then
                run networkctl reload
            else
                run systemctl start systemd-networkd.service
            fi
        fi
    fi
fi
if [ "$LIVE" -eq 0 ] && [ -z "$ROOT" ]; then
    warn "systemd is not running as PID 1 here: daemon-reload/networkctl skipped, takes effect at boot"
fi
if [ "$START" -eq 1 ]; then
    if [ "$LIVE" -eq 1 ]; then run systemctl restart hoistctl.service; else warn "--start skipped: systemd is not running"; fi
fi

if [ "$CHANGED" -eq 0 ]; then
    say "# nothing to change: installation is up to date"
else
    say "# $CHANGED file change(s)$( [ "$DRY_RUN" -eq 1 ] && printf ' would be made' )"
fi

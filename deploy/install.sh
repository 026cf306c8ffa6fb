#!/bin/sh
# Install follow on the robot (Debian/Ubuntu with systemd), as root:
#
#   sudo deploy/install.sh [--prefix /opt/follow] [--no-venv] [--no-enable]
#
# 1. copies what the robot runs from this checkout to PREFIX (unless it already is PREFIX):
#    the packages, pyproject.toml, README.md, deploy/ and docs/ (never tests/, out/, bench/,
#    logs or recordings), and builds PREFIX/.venv;
# 2. creates the system user `follow` (groups dialout and video: serial ports and camera)
#    and its working directory /var/lib/follow;
# 3. installs /etc/follow/robot.toml (from deploy/config/robot.toml, only when absent),
#    /etc/follow/zenoh/*.json5 and the systemd units (follow-bus, follow@<service>,
#    follow.target) with PREFIX substituted, then enables follow.target.
#
# DESTDIR=/some/root stages every file under that root instead and skips the steps that
# change the running system (user, systemctl): packaging, and the tests.
set -eu
src=$(cd "$(dirname "$0")/.." && pwd)
prefix=/opt/follow
venv=1
enable=1
while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) prefix=${2:?--prefix needs a directory}; shift 2 ;;
        --no-venv) venv=0; shift ;;
        --no-enable) enable=0; shift ;;
        *) echo "install.sh: unknown option $1" >&2; exit 2 ;;
    esac
done
# What the robot needs: the packages of pyproject.toml's [tool.setuptools.packages.find] and
# what pip and the units read.
SHIPPED="pyproject.toml README.md follow services shared experiments deploy docs"
root=${DESTDIR:-}
live=1
[ -n "$root" ] && live=0

if [ "$(cd "$src" && pwd)" != "$prefix" ]; then
    echo "copying $src -> $root$prefix"
    mkdir -p "$root$prefix"
    (cd "$src" && tar --exclude='__pycache__' -cf - $SHIPPED) | (cd "$root$prefix" && tar -xf -)
fi
if [ "$venv" = 1 ]; then
    python3 -m venv "$root$prefix/.venv"
    "$root$prefix/.venv/bin/pip" install --quiet "$root$prefix"
fi

install -d -m 755 "$root/etc/follow" "$root/etc/follow/zenoh" "$root/etc/systemd/system"
install -d -m 750 "$root/etc/follow/tls" "$root/var/lib/follow"
if [ ! -e "$root/etc/follow/robot.toml" ]; then
    install -m 644 "$src/deploy/config/robot.toml" "$root/etc/follow/robot.toml"
    echo "installed /etc/follow/robot.toml: edit ports, camera, template, then: follow run --config /etc/follow/robot.toml --check"
fi
install -m 644 "$src"/deploy/zenoh/*.json5 "$root/etc/follow/zenoh/"
for unit in "$src"/deploy/systemd/*.service "$src"/deploy/systemd/*.target; do
    sed "s#/opt/follow#$prefix#g" "$unit" > "$root/etc/systemd/system/$(basename "$unit")"
done
for dropin in "$src"/deploy/systemd/*.service.d; do
    install -d "$root/etc/systemd/system/$(basename "$dropin")"
    install -m 644 "$dropin"/*.conf "$root/etc/systemd/system/$(basename "$dropin")/"
done

if [ "$live" = 1 ]; then
    id follow >/dev/null 2>&1 || useradd --system --home-dir /var/lib/follow --shell /usr/sbin/nologin follow
    usermod -a -G dialout,video follow
    chown -R follow:follow /var/lib/follow
    chgrp follow /etc/follow/tls
    systemctl daemon-reload
    if [ "$enable" = 1 ]; then
        systemctl enable follow.target follow-bus.service follow-cpu-latency.service follow@hardware.service follow@controller.service \
            follow@tracker.service follow@perception.service follow@capture.service
        echo "enabled follow.target: systemctl start follow.target; journalctl -u 'follow*' -f"
    fi
fi
echo "done"

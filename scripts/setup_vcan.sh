#!/usr/bin/env bash
# Create and bring up a virtual SocketCAN interface on a developer's Linux machine (needs root / sudo).
# Then `python -m pytest -m vcan -n 0` and `dsptwin hil --interface socketcan --channel vcan0` use it.
set -euo pipefail
NAME="${1:-vcan0}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
$SUDO modprobe vcan
if ! ip link show "$NAME" >/dev/null 2>&1; then
    $SUDO ip link add dev "$NAME" type vcan
fi
$SUDO ip link set up "$NAME"
ip -details link show "$NAME"

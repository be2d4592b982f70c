#!/usr/bin/env bash
# Run the vcan-marked tests against a real SocketCAN vcan0.
#
# On a machine whose kernel has vcan up (scripts/setup_vcan.sh) they run natively. Otherwise (these CI
# machines: no CAN in the kernel) a Debian kernel that has it is booted under qemu without KVM with
# virtme-ng; the guest sees the host's root file system read-only and this working tree read-write, and runs
# the same Python on the same tree. Results (junit xml + exit code) are written under the tree so that this
# script fails when the guest tests fail, when none ran, when any was skipped, or when the VM did not run.
#
# Needs (installed by .ci/run): apt-get install -y qemu-system-x86 linux-image-amd64; pip install virtme-ng.
# Environment: PYTHON (interpreter, default python3), VCAN_KERNEL (default: newest /boot/vmlinuz-*),
# VCAN_VM_MEM (default 2G), VCAN_TESTS (default tests/hil/test_can_vcan.py).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="$("${PYTHON:-python3}" -c "import sys; print(sys.executable)")"  # the real binary, not a shim
TESTS="${VCAN_TESTS:-tests/hil/test_can_vcan.py}"
OUT="$ROOT/.vcan-results"
rm -rf "$OUT"
mkdir -p "$OUT"

# -n 0: no pytest-xdist workers (the default addopts start one per core); in the emulated guest each
# would be a fresh interpreter, ~200 s of imports.
PYTEST="DSPTWIN_REQUIRE_VCAN=1 PYTHONDONTWRITEBYTECODE=1 $PY -m pytest -m vcan -n 0 -p no:cacheprovider -rA \
--junitxml=$OUT/junit.xml $TESTS"

if [ -r /sys/class/net/vcan0/flags ] && [ $(( $(cat /sys/class/net/vcan0/flags) & 1 )) -eq 1 ]; then
    echo "vcan0 is up on this machine: running the vcan tests natively"
    (cd "$ROOT" && eval "$PYTEST"; echo $? > "$OUT/exit_code") || true
else
    KERNEL="${VCAN_KERNEL:-$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1 || true)}"
    if [ -z "$KERNEL" ] || [ ! -r "$KERNEL" ]; then
        echo "FAIL: no vcan0 and no kernel to boot (apt-get install -y linux-image-amd64)" >&2
        exit 1
    fi
    if ! command -v vng >/dev/null 2>&1; then
        echo "FAIL: no vcan0 and no virtme-ng (pip install virtme-ng; apt-get install -y qemu-system-x86)" >&2
        exit 1
    fi
    echo "booting $KERNEL under qemu (no KVM) to run the vcan tests"
    GUEST="cd $ROOT && modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0 \
&& ip -details link show vcan0 && { $PYTEST; echo \$? > $OUT/exit_code; }"
    vng --disable-kvm --force-9p -m "${VCAN_VM_MEM:-2G}" --cpus 2 --rwdir "$ROOT" --run "$KERNEL" \
        --user root --exec "$GUEST" || true
fi

if [ ! -s "$OUT/exit_code" ]; then
    echo "FAIL: the vcan tests did not run (no exit code under $OUT)" >&2
    exit 1
fi
rc="$(cat "$OUT/exit_code")"
"$PY" - "$OUT/junit.xml" "$rc" <<'PYEOF'
import sys
import xml.etree.ElementTree as ET

path, rc = sys.argv[1], int(sys.argv[2])
try:
    root = ET.parse(path).getroot()
except (OSError, ET.ParseError) as exc:
    sys.exit(f"FAIL: no junit results ({exc})")
suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
print(f"vcan tests: {n}, pytest exit code {rc}")
if rc != 0 or n["tests"] == 0 or n["failures"] or n["errors"] or n["skipped"]:
    sys.exit("FAIL: vcan tests failed, were skipped or none ran")
PYEOF

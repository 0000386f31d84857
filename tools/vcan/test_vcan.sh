#!/bin/bash
# The SocketCAN test tier (`make test-vcan`): pytest tests/vcan on a real vcan0.
#
#  - If vcan0 is usable on this host (a Linux box where
#      sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set vcan0 mtu 72; sudo ip link set up vcan0
#    was run), the tier runs directly here.
#  - Otherwise it prepares (cached) and boots a QEMU guest that has vcan0 and
#    runs the tier there, with this checkout and its .venv seen through 9p.
#
# Exit status = the tier's status.  Extra arguments go to pytest.
# Env: FJR_PYTHON (default .venv/bin/python of the checkout),
#      FJR_VCAN_FORCE_GUEST=1 (use the guest even if the host has vcan0),
#      FJR_VCAN_TIMEOUT (guest hard timeout, s, default 2400), and the FJR_VCAN_*
#      variables of tools/vcan/run_in_guest.sh and prepare_guest.sh.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd -P)
REPO=$(cd "$HERE/../.." && pwd -P)
cd "$REPO"
PY=${FJR_PYTHON:-$REPO/.venv/bin/python}
[ -x "$PY" ] || { echo "test_vcan: no Python at $PY (run \`make setup\`)" >&2; exit 2; }
export FJR_VCAN=1
CHANNEL=${FJR_VCAN_CHANNEL:-vcan0}

host_vcan_usable() {
    ip link show "$CHANNEL" >/dev/null 2>&1 || return 1
    "$PY" - "$CHANNEL" <<'EOF' >/dev/null 2>&1
import sys, can
bus = can.Bus(interface="socketcan", channel=sys.argv[1])
bus.shutdown()
EOF
}

T0=$EPOCHREALTIME
elapsed() { awk -v a="$T0" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }'; }

if [ "${FJR_VCAN_FORCE_GUEST:-0}" != 1 ] && host_vcan_usable; then
    echo "test_vcan: $CHANNEL is usable on this host: running the tier directly" >&2
    set +e
    "$PY" -m pytest tests/vcan -q "$@"
    rc=$?
    set -e
    echo "test_vcan: tier finished in $(elapsed) s with status $rc (host)" >&2
    exit $rc
fi

if [ "$(uname -s)" != Linux ] || [ "$(id -u)" != 0 ]; then
    echo "test_vcan: $CHANNEL is not usable here and the QEMU guest needs root on Linux." >&2
    echo "  On a Linux box: sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set vcan0 mtu 72; sudo ip link set up vcan0" >&2
    exit 2
fi

echo "test_vcan: $CHANNEL not usable on this host: running the tier in a QEMU guest" >&2
CACHE=${FJR_VCAN_CACHE:-/var/cache/fjr-vcan}
# The guest works on the host's checkout as root over 9p: keep it from writing
# pytest's cache there concurrently with host runs, and give its numba JIT cache
# a directory of its own (the guest's CPU differs from the host's; persistent,
# so the next guest run reuses the compiled code).
# Hypothesis' pytest plugin is not used here and costs seconds to import in the guest.
export PYTEST_ADDOPTS="${PYTEST_ADDOPTS:+$PYTEST_ADDOPTS }-p no:cacheprovider -p no:hypothesispytest"
export NUMBA_CACHE_DIR=${FJR_VCAN_NUMBA_CACHE_DIR:-$CACHE/numba-cache}
mkdir -p "$NUMBA_CACHE_DIR"
"$HERE/prepare_guest.sh" >/dev/null
# Compile the HIL kernels here, for a fixed generic x86-64 CPU, into the guest's
# cache (tools/vcan/warm_numba.py): compiling them in the guest takes minutes.
# Skipped while the kernels' sources and numba are unchanged (numba's own index
# still checks every source file's stamp in the guest).
export NUMBA_CPU_NAME=${NUMBA_CPU_NAME:-generic}
warm_stamp() {
    {
        echo "$NUMBA_CPU_NAME ${NUMBA_CPU_FEATURES:-}"
        "$PY" -c 'import numba, sys; print(numba.__version__, sys.version)'
        find "$REPO/fjr_rt" "$REPO/plant_emulator" "$HERE/warm_numba.py" -name '*.py' \
            -printf '%p %s %T@\n' | sort
    } | sha256sum | cut -d' ' -f1
}
STAMP=$(warm_stamp)
if [ "$(cat "$NUMBA_CACHE_DIR/warm.stamp" 2>/dev/null)" != "$STAMP" ]; then
    echo "test_vcan: compiling the kernels for the guest (NUMBA_CPU_NAME=$NUMBA_CPU_NAME)" >&2
    if "$PY" "$HERE/warm_numba.py"; then
        echo "$STAMP" > "$NUMBA_CACHE_DIR/warm.stamp"
    else
        echo "test_vcan: warning: warm_numba.py failed; the guest compiles the kernels itself" >&2
    fi
fi
echo "test_vcan: guest ready after $(elapsed) s; booting" >&2
set +e
"$HERE/run_in_guest.sh" "$PY" -m pytest tests/vcan -q "$@"
rc=$?
set -e
echo "test_vcan: tier finished in $(elapsed) s with status $rc (QEMU guest)" >&2
exit $rc

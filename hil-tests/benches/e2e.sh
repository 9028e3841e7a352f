#!/usr/bin/env bash
# End-to-end benchmark of locd, and locd next to gpsd, in one invocation. Prints figures; never fails on them.
#
#   hil-tests/benches/e2e.sh [--seconds N] [--only nominal|stress|gpsd|"1 client"|...]
#
# Installs Debian's gpsd (not a dependency of the project) if it is missing, builds locd in release mode, and runs
# the `e2e` bench target (hil-tests/benches/e2e/), which starts target/release/locd against the emulated devices on ptys.
# The output ends with one line per figure for scripts: `ratio locd/gpsd cpu_per_sentence=X latency_p50=Y
# latency_p99=Z` and `case NAME p99_ms=X cpu_pct=Y rss_mb=Z dropped=N` (docs/benchmarks.md).
# For load-independent figures of the daemon's cost per NMEA sentence, hil-tests/benches/nmea_instructions.py counts
# its instructions (callgrind), system calls (strace) and wake-ups, and gpsd's.
set -euo pipefail
cd "$(dirname "$0")/../.."

if ! command -v gpsd >/dev/null 2>&1 && [ ! -x /usr/sbin/gpsd ]; then
    echo "installing gpsd (Debian package) for the comparison..."
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gpsd gpsd-clients >/dev/null
fi
# The Debian package may start its own gpsd through systemd; the benchmark starts its own on a private port.

echo "machine: $(nproc) cores; $(uptime)"
cargo bench --bench e2e -- "$@"

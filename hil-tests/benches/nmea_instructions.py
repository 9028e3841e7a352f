#!/usr/bin/env python3
"""Instructions per NMEA sentence in `locd run`, counted by valgrind (callgrind), so the figure does not move with the
machine's load the way CPU time does.

    hil-tests/benches/nmea_instructions.py [--locd BINARY]... [--sentences 400,1200]

For each binary (default target/release/locd) and each count N, starts `valgrind --tool=callgrind locd run` with only a GPS (`setup = false`) on a pseudo-terminal,
watches the pose with one client (`?WATCH={"enable":true,"pose":true}`), writes N sentences (GGA, RMC, GST, VTG at
10 epochs per second, one write per sentence, as the e2e benchmark's gpsd case does), then stops the daemon with
SIGTERM. The difference of the totals of two counts, divided by the difference of the counts, is the daemon's
user-space instructions per sentence without its start-up and shutdown. Two builds that differ only in one part
(the NMEA decoder, say) give that part's cost per sentence as the difference of their figures. Kernel work (reads,
writes, epoll) is not counted.
"""

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

EPOCH_HZ = 10.0


def checksum(body: str) -> str:
    x = 0
    for b in body.encode():
        x ^= b
    return f"${body}*{x:02X}\r\n"


def epoch_sentences(k: int) -> list[str]:
    """One epoch of a receiver driving a 20 m circle at 1 m/s near the USC campus."""
    t = k / EPOCH_HZ
    secs = 10 * 3600 + 5 * 60 + t
    hh, rem = divmod(secs, 3600)
    mm, ss = divmod(rem, 60)
    utc = f"{int(hh):02d}{int(mm):02d}{ss:05.2f}"
    angle = t / 20.0
    lat = 34.018552 + 20.0 * math.sin(angle) / 111_320.0
    lon = -118.289507 + 20.0 * (1.0 - math.cos(angle)) / (111_320.0 * math.cos(math.radians(34.0185)))
    lat_d, lat_m = int(lat), (lat - int(lat)) * 60.0
    lon_a = abs(lon)
    lon_d, lon_m = int(lon_a), (lon_a - int(lon_a)) * 60.0
    lat_s = f"{lat_d:02d}{lat_m:010.7f},N"
    lon_s = f"{lon_d:03d}{lon_m:010.7f},W"
    track = (math.degrees(angle) + 90.0) % 360.0
    knots = 1.0 / 0.514444
    return [
        checksum(f"GPGGA,{utc},{lat_s},{lon_s},1,09,0.9,71.5,M,-35.1,M,,"),
        checksum(f"GPRMC,{utc},A,{lat_s},{lon_s},{knots:.3f},{track:.1f},121226,12.0,E,A"),
        checksum(f"GPGST,{utc},1.18,1.2,0.9,45.0,1.0,1.1,2.0"),
        checksum(f"GPVTG,{track:.1f},T,{track:.1f},M,{knots:.3f},N,{knots * 1.852:.3f},K,A"),
    ]


def run(locd: str, sentences: int, out_dir: str) -> tuple[int, int]:
    """The daemon's instructions over one run, and the sentences it took as frames."""
    master, slave = os.openpty()
    pts = os.ttyname(slave)
    gps = os.path.join(out_dir, "gps")
    if os.path.lexists(gps):
        os.unlink(gps)
    os.symlink(pts, gps)
    sock = os.path.join(out_dir, "locd.sock")
    state = os.path.join(out_dir, "state")
    os.makedirs(state, exist_ok=True)
    config = os.path.join(out_dir, "locd.toml")
    with open(config, "w") as f:
        f.write(f'[server]\nsocket = "{sock}"\n\n[state]\ndir = "{state}"\n\n[gps]\npath = "{gps}"\nsetup = false\n')
    out = os.path.join(out_dir, f"callgrind.{sentences}")
    log = open(os.path.join(out_dir, f"locd.{sentences}.log"), "w")
    daemon = subprocess.Popen(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", locd, "run", "--config", config],
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=log,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    try:
        deadline = time.monotonic() + 60
        client = socket.socket(socket.AF_UNIX)
        while True:
            try:
                client.connect(sock)
                break
            except OSError:
                if daemon.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"locd did not serve {sock}; see {log.name}")
                time.sleep(0.1)
        client.sendall(b'?WATCH={"enable":true,"pose":true}\n')
        client.setblocking(False)
        # Wait until the daemon reads the port before timing the feed.
        time.sleep(3.0)
        start = time.monotonic()
        written, k = 0, 0
        while written < sentences:
            due = start + k / EPOCH_HZ
            while (now := time.monotonic()) < due:
                time.sleep(min(0.01, due - now))
                drain(client)
            for s in epoch_sentences(k):
                if written == sentences:
                    break
                os.write(master, s.encode())
                written += 1
            k += 1
        time.sleep(1.0)
        drain(client)
        frames = gps_frames(client)
        # The first sentences go to recognising the receiver; a run that lost more than that is no measurement.
        if frames < sentences - 8:
            raise SystemExit(f"locd took {frames} of {sentences} sentences as frames; see {log.name}")
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
        os.close(master)
        os.close(slave)
    with open(out) as f:
        for line in f:
            if line.startswith("totals:") or line.startswith("summary:"):
                return int(line.split()[1]), frames
    raise SystemExit(f"no totals in {out}")


def gps_frames(client: socket.socket) -> int:
    """The GPS's frame count in `?STATUS;`."""
    client.setblocking(True)
    client.sendall(b"?STATUS;\n")
    buf = b""
    while True:
        buf += client.recv(65536)
        for line in buf.split(b"\n"):
            if line.startswith(b'{"class":"STATUS"'):
                status = json.loads(line)
                gps = next(d for d in status["devices"] if d["device"] == "gps")
                return gps["frames"]


def drain(client: socket.socket) -> None:
    try:
        while client.recv(65536):
            pass
    except BlockingIOError:
        pass


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--locd", action="append")
    p.add_argument("--sentences", default="400,1200")
    a = p.parse_args()
    counts = sorted(int(n) for n in a.sentences.split(","))
    per_sentence = {}
    for locd in a.locd or ["target/release/locd"]:
        totals = {}
        with tempfile.TemporaryDirectory(prefix="locd-nmea-ir-") as d:
            for n in counts:
                totals[n] = run(locd, n, d)
                print(f"{locd}: {n} sentences written, {totals[n][1]} read, {totals[n][0]:,} instructions", flush=True)
        (t0, n0), (t1, n1) = totals[counts[0]], totals[counts[-1]]
        per_sentence[locd] = (t1 - t0) / (n1 - n0)
        print(f"{locd}: {per_sentence[locd]:,.0f} instructions per sentence", flush=True)
    base = next(iter(per_sentence.values()))
    for locd, per in per_sentence.items():
        print(f"  {locd}: {per:,.0f} per sentence, {100 * (per - base) / base:+.1f} % against the first")


if __name__ == "__main__":
    sys.exit(main())

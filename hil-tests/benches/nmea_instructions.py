#!/usr/bin/env python3
"""The daemon's cost per NMEA sentence counted by tools rather than timed, so the figure does not move with the
machine's load the way CPU time does: user-space instructions (valgrind's callgrind) or system calls (strace -c).

    hil-tests/benches/nmea_instructions.py [--locd BINARY]... [--gpsd] [--tool callgrind|strace|wakeups]
                                           [--clients N] [--gap-ms MS] [--sentences 400,1200]

For each binary (default target/release/locd) and each count N, starts `locd run` under the tool with only a GPS
(`setup = false`) on a pseudo-terminal, watches the pose with `--clients` clients (default 1;
`?WATCH={"enable":true,"pose":true}`), writes N sentences (GGA, RMC, GST, VTG at 10 epochs per second, one write per
sentence, as the e2e benchmark's gpsd case does), then stops the daemon with SIGTERM. The difference of the totals
of two counts, divided by the difference of the sentences written, is the daemon's cost per sentence without its
start-up and shutdown. `--gpsd` also runs Debian's gpsd (`gpsd -N -n -b`, its clients sending
`?WATCH={"enable":true,"json":true}`) on the same stream and prints locd's figures as ratios to its. Two locd builds
that differ only in one part give that part's cost as the difference of their figures. callgrind does not count
kernel work (reads, writes, epoll); strace counts the system calls that cause it, by name. `--tool wakeups` runs
the daemon as it is and counts its context switches (each a wake-up for the next event, the costliest part of a
sentence's CPU) and its on-CPU time from /proc, which is timed and so moves with the load.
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
import tty

EPOCH_HZ = 10.0
GPSD = "/usr/sbin/gpsd"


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


class Tool:
    """How a daemon is run under the counting tool, and what it counted."""

    def __init__(self, name: str):
        self.name = name
        self.key = {"callgrind": "instructions", "strace": "total", "wakeups": "wakeups"}[name]
        self.unit = {"callgrind": "instructions", "strace": "system calls", "wakeups": "wake-ups"}[name]
        self.counted: dict[str, int] = {}

    def command(self, out: str) -> list[str]:
        if self.name == "callgrind":
            return ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        if self.name == "wakeups":
            return []
        return ["strace", "-f", "-c", "-o", out]

    def before_stop(self, pid: int) -> None:
        """wakeups: the daemon's threads' context switches and on-CPU time (schedstat, ns), read while it runs."""
        if self.name != "wakeups":
            return
        counted = {"wakeups": 0, "involuntary": 0, "cpu_ns": 0}
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/status") as f:
                for line in f:
                    if line.startswith("voluntary_ctxt_switches:"):
                        counted["wakeups"] += int(line.split()[1])
                    elif line.startswith("nonvoluntary_ctxt_switches:"):
                        counted["involuntary"] += int(line.split()[1])
            with open(f"/proc/{pid}/task/{task}/schedstat") as f:
                counted["cpu_ns"] += int(f.read().split()[0])
        self.counted = counted

    def daemon_pid(self, pid: int) -> int:
        """The daemon's process id, given the tool's."""
        if self.name in ("callgrind", "wakeups"):
            return pid
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return int(f.read().split()[0])

    def totals(self, out: str) -> dict[str, int]:
        """callgrind: {"instructions": N}; strace: calls by system call name, and "total"; wakeups: voluntary
        context switches (the daemon going to sleep for its next event), involuntary ones, on-CPU nanoseconds."""
        if self.name == "wakeups":
            return self.counted
        with open(out) as f:
            lines = f.readlines()
        if self.name == "callgrind":
            for line in lines:
                if line.startswith("totals:") or line.startswith("summary:"):
                    return {"instructions": int(line.split()[1])}
            raise SystemExit(f"no totals in {out}")
        calls = {}
        for line in lines:
            fields = line.split()
            # % time, seconds, usecs/call, calls, [errors,] syscall
            if len(fields) >= 5 and fields[0][0].isdigit() and fields[3].isdigit():
                calls[fields[-1]] = int(fields[3])
        if "total" not in calls:
            raise SystemExit(f"no strace summary in {out}")
        return calls


def run(kind: str, binary: str, tool: Tool, sentences: int, clients: int, out_dir: str, gap: float = 0.0) -> dict[str, int]:
    """The daemon's totals over one run."""
    master, slave = os.openpty()
    pts = os.ttyname(slave)
    tty.setraw(slave)
    gps = os.path.join(out_dir, "gps")
    if os.path.lexists(gps):
        os.unlink(gps)
    os.symlink(pts, gps)
    out = os.path.join(out_dir, f"{tool.name}.{kind}.{sentences}")
    # gpsd drops root for an unprivileged user, who must still be able to write the tool's output.
    os.chmod(out_dir, 0o755)
    with open(out, "w"):
        pass
    os.chmod(out, 0o666)
    log = open(os.path.join(out_dir, f"{kind}.{sentences}.log"), "w")
    if kind == "locd":
        sock = os.path.join(out_dir, "locd.sock")
        state = os.path.join(out_dir, "state")
        os.makedirs(state, exist_ok=True)
        config = os.path.join(out_dir, "locd.toml")
        with open(config, "w") as f:
            f.write(f'[server]\nsocket = "{sock}"\n\n[state]\ndir = "{state}"\n\n[gps]\npath = "{gps}"\nsetup = false\n')
        argv = [binary, "run", "--config", config]
        address, family = sock, socket.AF_UNIX
        watch = b'?WATCH={"enable":true,"pose":true}\n'
    else:
        port = free_tcp_port()
        argv = [binary, "-N", "-n", "-b", "-S", str(port), pts]
        address, family = ("127.0.0.1", port), socket.AF_INET
        watch = b'?WATCH={"enable":true,"json":true}\n'
    daemon = subprocess.Popen(
        tool.command(out) + argv,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=log,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    watchers = []
    try:
        deadline = time.monotonic() + 60
        for _ in range(clients):
            while True:
                client = socket.socket(family)
                try:
                    client.connect(address)
                    break
                except OSError:
                    client.close()
                    if daemon.poll() is not None or time.monotonic() > deadline:
                        raise SystemExit(f"{kind} did not serve {address}; see {log.name}")
                    time.sleep(0.1)
            client.sendall(watch)
            client.setblocking(False)
            watchers.append(client)
        # Wait until the daemon reads the port before timing the feed.
        time.sleep(3.0)
        start = time.monotonic()
        written, k = 0, 0
        while written < sentences:
            due = start + k / EPOCH_HZ
            while (now := time.monotonic()) < due:
                time.sleep(min(0.01, due - now))
                for c in watchers:
                    drain(c)
            for s in epoch_sentences(k):
                if written == sentences:
                    break
                os.write(master, s.encode())
                written += 1
                if gap > 0:
                    time.sleep(gap)
            k += 1
        time.sleep(1.0)
        for c in watchers:
            drain(c)
        if kind == "locd":
            frames = gps_frames(watchers[0])
            # The first sentences go to recognising the receiver; a run that lost more than that is no measurement.
            if frames < sentences - 8:
                raise SystemExit(f"locd took {frames} of {sentences} sentences as frames; see {log.name}")
        # valgrind runs the daemon in its own process; strace runs it as its child and waits for it.
        tool.before_stop(tool.daemon_pid(daemon.pid))
        os.kill(tool.daemon_pid(daemon.pid), signal.SIGTERM)
        daemon.wait(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
        for c in watchers:
            c.close()
        os.close(master)
        os.close(slave)
    return tool.totals(out)


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    p.add_argument("--gpsd", action="store_true", help="also run /usr/sbin/gpsd on the same stream")
    p.add_argument("--tool", choices=["callgrind", "strace", "wakeups"], default="callgrind")
    p.add_argument("--clients", type=int, default=1)
    p.add_argument("--sentences", default="400,1200")
    p.add_argument(
        "--gap-ms",
        type=float,
        default=0.0,
        help="pause after each sentence (default 0: each epoch's sentences back to back, as the e2e benchmark writes "
        "them, so how many a read takes depends on how fast the daemon is and on the load; a few ms make every "
        "sentence its own read, as on a serial line, and the counts the same from run to run)",
    )
    a = p.parse_args()
    tool = Tool(a.tool)
    counts = sorted(int(n) for n in a.sentences.split(","))
    daemons = [("locd", b) for b in a.locd or ["target/release/locd"]]
    if a.gpsd:
        daemons.append(("gpsd", GPSD))
    per_sentence = {}
    for kind, binary in daemons:
        totals = {}
        with tempfile.TemporaryDirectory(prefix="locd-nmea-cost-") as d:
            for n in counts:
                totals[n] = run(kind, binary, tool, n, a.clients, d, a.gap_ms / 1000.0)
                shown = ", ".join(f"{k} {v:,}" for k, v in sorted(totals[n].items(), key=lambda kv: -kv[1])[:10])
                print(f"{binary}: {n} sentences written; {shown}", flush=True)
        t0, t1 = totals[counts[0]], totals[counts[-1]]
        n = counts[-1] - counts[0]
        per = {k: (t1.get(k, 0) - t0.get(k, 0)) / n for k in set(t0) | set(t1)}
        per_sentence[binary] = per
        by_name = sorted(((k, v) for k, v in per.items() if k != tool.key and abs(v) >= 0.05), key=lambda kv: -kv[1])
        detail = "".join(f"; {k} {v:.2f}" for k, v in by_name)
        print(f"{binary}: {per[tool.key]:,.2f} {tool.unit} per sentence, {a.clients} client(s){detail}", flush=True)
    base = next(iter(per_sentence.values()))[tool.key]
    for binary, per in per_sentence.items():
        print(f"  {binary}: {per[tool.key]:,.2f} per sentence, {100 * (per[tool.key] - base) / base:+.1f} % against the first")
    if a.gpsd:
        gpsd = per_sentence[GPSD][tool.key]
        for binary, per in per_sentence.items():
            if binary != GPSD:
                print(f"  {binary} / gpsd: {tool.unit} per sentence {per[tool.key] / gpsd:.3f}")


if __name__ == "__main__":
    sys.exit(main())

"""What `emu run --live` costs at speed 1 (docs/live.md): the CPU time of the emulator's
process, per wall second, for a paced building run

  - plain (`--speed 1`),
  - live (`--live`: every switch on HTTP, nobody asking),
  - live with CLIENTS outside clients each polling every switch once a second
    (`GET /rpc/Shelly.GetStatus`, as a home-automation hub does),

each its own process, in turns, REPEATS times; the live ones with the lab servers on each
of LAB_LINKS (`--lab-link`: http, their WebSockets to the switches' ports; wlan, the
emulated WLAN). The clients run in this process, so they are not counted in the emulator's
CPU; the answers they got and their latency are printed.

    .venv/bin/python tools/bench_live.py --duration 120 --clients 10 --repeats 2 \
        --lab-links http,wlan

``--status-poll-s S`` makes the lab servers poll every switch every S s (the scenario's 300 s:
a poll every 12.5 s in all), to weigh their own traffic; ``--kinds`` picks the runs.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "green_building_peak.yaml"


def _scenario(directory: Path, status_poll_s: float | None) -> Path:
    """The afternoon building, its servers' status poll at ``status_poll_s`` if given."""
    if status_poll_s is None:
        return SCENARIO
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    scenario = yaml.load(SCENARIO.read_text())
    scenario["building"].setdefault("wlan", {})["status_poll_s"] = status_poll_s
    path = directory / "scenario.yaml"
    with path.open("w") as f:
        yaml.dump(scenario, f)
    return path


def _emu(scenario: Path, out: Path, duration: float, lab_link: str | None) -> subprocess.Popen:
    command = [sys.executable, "-m", "emu.cli", "run", str(scenario), "--duration", str(duration),
               "--speed", "1", "--out", str(out)]  # fmt: skip
    if lab_link is not None:
        command += ["--live", "--base-port", "0", "--lab-link", lab_link]
    return subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)


def _cpu_s(pid: int) -> float:
    """A running process's CPU time so far (user + system), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait(process: subprocess.Popen) -> float:
    """Wait for the process; its CPU seconds in all."""
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    return usage.ru_utime + usage.ru_stime


def _going(process: subprocess.Popen) -> float:
    """Read the run's stderr up to its first progress line (it is built and going); the
    emulated time it gives."""
    assert process.stderr is not None
    for line in process.stderr:
        if '"emulated_s"' in line:
            return float(json.loads(line)["emulated_s"])
    raise RuntimeError("the run ended before it went")


async def _poll(urls: list[str], clients: int, until: float) -> tuple[int, int, list[float]]:
    """Each client GETs every switch's status once a second until ``until`` (monotonic)."""
    from aiohttp import ClientSession, ClientTimeout

    ok = failed = 0
    latencies: list[float] = []

    async def client(session: ClientSession, k: int) -> None:
        nonlocal ok, failed
        tick = time.monotonic() + k / clients  # the clients spread over the second
        while tick < until:
            await asyncio.sleep(max(0.0, tick - time.monotonic()))
            for url in urls:
                t = time.monotonic()
                try:
                    async with session.get(url + "rpc/Shelly.GetStatus") as r:
                        await r.read()
                        ok += r.status == 200
                        failed += r.status != 200
                except Exception:  # noqa: BLE001 - counted: the run may end meanwhile
                    failed += 1
                latencies.append(time.monotonic() - t)
            tick += 1.0

    async with ClientSession(timeout=ClientTimeout(total=5)) as session:
        await asyncio.gather(*(client(session, k) for k in range(clients)))
    return ok, failed, latencies


def _urls(process: subprocess.Popen, count: int) -> list[str]:
    urls = []
    assert process.stderr is not None
    while len(urls) < count:
        line = process.stderr.readline()
        if not line:
            raise RuntimeError("the run ended before it served its switches")
        found = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        if found:
            urls.append(found.group(1))
    return urls


def one(
    scenario: Path, kind: str, lab_link: str, duration: float, clients: int, directory: Path
) -> dict:
    """One run; its CPU time per wall second from its first progress line (built, going:
    the start-up is left out) to its end (collation and summary included)."""
    out = directory / f"{kind}-{lab_link}"
    process = _emu(scenario, out, duration, lab_link if kind != "plain" else None)
    polled = None
    urls = _urls(process, 24) if kind != "plain" else []  # the default building's switches
    reached = _going(process)
    t0, cpu0 = time.monotonic(), _cpu_s(process.pid)
    if kind == "clients":
        polling_s = duration - reached - 2.0  # (at speed 1: until 2 s before the end)
        until = t0 + polling_s
        ok, failed, lat = asyncio.run(_poll(urls, clients, until))
        lat.sort()
        polled = {
            "answered": ok,
            "failed": failed,
            "per_s": round(ok / polling_s, 1),
            "latency_ms_median": round(1e3 * lat[len(lat) // 2], 2) if lat else None,
            "latency_ms_p99": round(1e3 * lat[int(len(lat) * 0.99)], 2) if lat else None,
        }
    assert process.stderr is not None
    process.stderr.read()
    cpu_s = _wait(process)
    wall = time.monotonic() - t0
    return {"kind": kind, "lab_link": lab_link if kind != "plain" else None,
            "cpu_s": round(cpu_s, 2), "measured_wall_s": round(wall, 2),
            "cpu_per_wall": round((cpu_s - cpu0) / wall, 4), "polled": polled}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=120.0, help="emulated (= wall) s")
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--lab-links", default="http", help="comma-separated: http, wlan")
    parser.add_argument("--kinds", default="plain,live,clients", help="comma-separated")
    parser.add_argument("--status-poll-s", type=float, help="the servers' poll of a switch")
    args = parser.parse_args()
    kinds = args.kinds.split(",")
    runs = [("plain", "-")] if "plain" in kinds else []
    runs += [(k, link) for link in args.lab_links.split(",") for k in kinds if k != "plain"]
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        scenario = _scenario(Path(tmp), args.status_poll_s)
        for r in range(args.repeats):
            for kind, link in runs:
                result = one(scenario, kind, link, args.duration, args.clients, Path(tmp) / str(r))
                print(json.dumps({"repeat": r, **result}), flush=True)


if __name__ == "__main__":
    main()

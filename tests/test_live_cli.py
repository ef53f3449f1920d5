"""The live test-bed from the command line: `emu run --live` stopped by Ctrl-C like any run
(its servers closed), and the options' bad values refused with a reason (exit 2)."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import refused

from emu.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_ctrl_c_stops_a_live_run_and_closes_its_switches(tmp_path):
    out = tmp_path / "live"
    process = subprocess.Popen(
        [sys.executable, "-m", "emu.cli", "run", str(ROOT / "scenarios/green_building_peak.yaml"),
         "--live", "--base-port", "0", "--duration", "600", "--out", str(out)],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ports = []
        for _ in range(200):  # bounded: the 24 switch lines come first
            line = process.stderr.readline()
            found = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
            if found:
                ports.append(int(found.group(1)))
            if len(ports) == 24 or not line:
                break
        assert len(ports) == 24
        with socket.create_connection(("127.0.0.1", ports[5]), timeout=5) as s:
            s.sendall(b"GET /rpc/Switch.Set?id=0&on=false HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      b"Connection: close\r\n\r\n")  # fmt: skip
            answer = s.makefile("rb").read()
        assert answer.startswith(b"HTTP/1.1 200") and answer.endswith(b'{"was_on": true}')
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["signal"] == "SIGINT"
    (event,) = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert event["kind"] == "user" and event["data"]["port"] == 0
    assert all(refused(port) for port in ports)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controller", "area/1/0"], "expected NODE=URL"),
        (["--controller", "area/1/0=ftp://x"], "must be ws://"),
        (["--controller", "area/9/9=ws://127.0.0.1:9/"], "no controller area/9/9"),
        (["--lab-link", "wlan"], "--lab-link: only with --live"),
        (["--live", "--lab-link", "udp"], "'udp' is not one of 'http', 'wlan'"),
        (["--controller", "cluster/x=ws://127.0.0.1:9/"], "or cluster/K"),
        (
            ["--controller", "cluster/2=ws://127.0.0.1:9/"],  # (one worker: every cluster here)
            "no controller cluster/2 (the run has area/1/0, cluster/0, cluster/1)",
        ),
        (["--workers", "2", "--controller", "cluster/0=ws://x/"], "use --workers 1"),
        (["--controller", "cluster/1=ws://127.0.0.1:9/"], "cannot reach the controller of"),
    ],
)
def test_bad_controller_options_are_refused(tmp_path, args, message):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("duration_s: 5\nhouses:\n  count: 40\ntopology:\n  clusters: 2\n")
    result = CliRunner().invoke(main, ["run", str(scenario), "--out", str(tmp_path / "o"), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output


def test_emu_vtn_refuses_a_bad_events_file(tmp_path):
    pytest.importorskip("openleadr", reason="the openadr extra")
    bad = tmp_path / "ev.yaml"
    bad.write_text("events:\n  - {start_s: 1, duration_s: 5, signal: PRICE, type: x, value: 1}\n")
    result = CliRunner().invoke(main, ["vtn", str(bad)])
    assert result.exit_code == 2
    assert "signal must be one of" in result.output

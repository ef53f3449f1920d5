"""Outside controllers over WebSocket (docs/live.md): the protocol's messages, the example
controller in lockstep giving the built-in controller's bytes, and a controller that sends
garbage or dies: closed with a reason, recorded, its children on their last limits and then
their fail-safe share."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from aiohttp import WSMsgType, web
from hypothesis import given
from hypothesis import strategies as st

from emu.live.controller import ExternalControllers, Garbage, parse_controllers, parse_limits
from emu.live.threads import ServerThread
from emu.record.results import read_table
from emu.run import run_scenario
from emu.run.attach import AttachError
from emu.scenario import load_scenario, scenario_from_dict, with_overrides
from emu.scenario.faults import safe_share_w_per_house

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from least_squares_controller import allocate as example_allocate  # noqa: E402

from devices.algorithms import allocate  # noqa: E402


def test_controller_specs_are_checked():
    assert parse_controllers(["area/1/0=ws://127.0.0.1:9/"]) == {"area/1/0": "ws://127.0.0.1:9/"}
    for bad in ["area/1/0", "top=ws://x/", "area/1/0=ftp://x/", "controller/0=ws://x/"]:
        with pytest.raises(ValueError):
            parse_controllers([bad])
    with pytest.raises(ValueError, match="twice"):
        parse_controllers(["area/1/0=ws://a/", "area/1/0=ws://b/"])


@given(
    counted=st.lists(st.floats(0, 1e7), max_size=12),
    limit=st.floats(0, 1e8) | st.none(),
)
def test_the_example_allocation_is_the_built_in_one_bit_for_bit(counted, limit):
    built_in = allocate(counted, math.inf if limit is None else limit)
    assert [math.inf if w is None else w for w in example_allocate(counted, limit)] == built_in


@pytest.mark.parametrize(
    "text, reason",
    [
        ("nope", "not JSON"),
        ("[]", "limits"),
        ('{"type": "limit"}', "limits"),
        ('{"type": "limits", "node": "area/2/0", "period": 3, "limits_w": [1, 2]}', "area/2/0"),
        ('{"type": "limits", "period": 4, "limits_w": [1, 2]}', "period 4"),
        ('{"type": "limits", "period": true, "limits_w": [1, 2]}', "period"),
        ('{"type": "limits", "period": 3, "limits_w": [1]}', "2 numbers"),
        ('{"type": "limits", "period": 3, "limits_w": [1, -2]}', "-2"),
        ('{"type": "limits", "period": 3, "limits_w": [1, "2"]}', "'2'"),
        ('{"type": "limits", "period": 3, "limits_w": [1, true]}', "True"),
        ('{"type": "limits", "period": 3, "limits_w": [1, 1e300]}', "1e+300"),
        ('{"type": "limits", "period": 3, "limits_w": [1, NaN]}', "nan"),
        (None, "text"),
    ],
)
def test_garbage_answers_are_named(text, reason):
    with pytest.raises(Garbage, match=reason.replace("+", r"\+")):
        parse_limits(text, "area/1/0", 3, 2)


def test_a_good_answer_is_its_limits():
    text = '{"type": "limits", "node": "area/1/0", "period": 3, "limits_w": [1.5, null]}'
    assert parse_limits(text, "area/1/0", 3, 2) == [1.5, math.inf]


@given(st.text(max_size=200))
def test_any_text_is_limits_or_garbage(text):
    try:
        limits = parse_limits(text, "area/1/0", 0, 1)
    except Garbage:
        return
    assert len(limits) == 1 and limits[0] >= 0


# -- runs ------------------------------------------------------------------------------------

TWO_LAYERS = {
    "name": "two-layers",
    "duration_s": 120.0,
    "houses": {"count": 120},
    "topology": {"kind": "distributed", "clusters": 4, "degree": 4},
    "supply": {"series": [{"t_s": 0, "w_per_house": 1080}, {"t_s": 60, "w_per_house": 900}]},
}


class ScriptedController:
    """An outside controller in a thread: answers ``good`` reports correctly, then does
    ``then`` ("garbage": a message that is not JSON; "die": drops the connection; "silent":
    answers nothing more)."""

    def __init__(self, good: int, then: str) -> None:
        self.good, self.then = good, then
        self.answered = 0
        self.closed: tuple[int | None, str] | None = None
        self.hello: dict | None = None
        self.server = ServerThread(name="test-controller")
        app = web.Application()
        app.router.add_get("/", self.handler)
        (port,) = self.server.start(lambda: [(app, 0)])
        self.url = f"ws://127.0.0.1:{port}/"

    async def handler(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse()
        await ws.prepare(request)
        while True:
            message = await ws.receive()
            if message.type != WSMsgType.TEXT:
                self.closed = (message.data, message.extra)  # CLOSE: the code and the reason
                break
            m = json.loads(message.data)
            if m["type"] == "hello":
                self.hello = m
                continue
            if self.answered == self.good:
                if self.then == "die":
                    request.transport.abort()  # as a process that was killed
                    return ws
                if self.then == "garbage":
                    await ws.send_str("garbage, not JSON")
                continue  # "silent": no answer
            limits = example_allocate([c["counted_w"] for c in m["children"]], m["limit_w"])
            await ws.send_json({"type": "limits", "period": m["period"], "limits_w": limits})
            self.answered += 1
        return ws


def _events(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


@pytest.mark.slow
@pytest.mark.parametrize("then", ["garbage", "die", "silent"])
def test_a_lost_controller_is_survived_with_the_last_limits_then_the_fail_safe(tmp_path, then):
    scenario = scenario_from_dict(TWO_LAYERS)
    fake = ScriptedController(good=5, then=then)
    try:
        external = ExternalControllers({"area/1/0": fake.url}, answer_timeout_s=1.0)
        out = tmp_path / then
        outcome = run_scenario(scenario, out, attachments=[external], workers=1)
    finally:
        fake.server.stop(linger_s=0.0)
    assert outcome.summary["emulated_s"] == 120.0 and not outcome.interrupted
    assert fake.hello is not None and fake.hello["children"] == [0, 1, 2, 3]
    (event,) = _events(out)
    assert event["kind"] == "controller" and event["data"]["node"] == "area/1/0"
    if then == "garbage":
        assert event["data"]["reason"] == "garbage: not JSON"
        assert fake.closed == (1008, "not JSON")  # closed with the reason
    elif then == "silent":
        assert event["data"]["reason"] == "no answer within 1 s"
        assert fake.closed == (1008, "no answer in time")
    else:
        assert "closed the connection" in event["data"]["reason"]
    lost_at = event["t_s"]

    power = read_table(out / "power").to_pandas()
    clusters = power[power["cluster"] >= 0]
    period, offset = fake.hello["period_s"], fake.hello["offset_s"]
    assert lost_at == pytest.approx(offset + 5 * period)  # the 6th allocation: no answer
    timeout = scenario.failsafe.parent_timeout_periods * period
    # after the loss and until the fail-safe: the last limits, unchanged
    kept = clusters[(clusters["t_s"] > lost_at) & (clusters["t_s"] < lost_at + timeout - 1)]
    assert len(kept) and kept.groupby("cluster")["limit_w"].nunique().eq(1).all()
    # then, once the parent has been silent for parent_timeout_periods: the safe share
    safe = safe_share_w_per_house(scenario) * 30  # 30 houses per cluster
    late = clusters[clusters["t_s"] > lost_at + timeout + period + 1]
    assert len(late) and (late["limit_w"].round(6) == round(safe, 6)).all()


def test_an_unreachable_controller_stops_the_run_before_it_starts(tmp_path):
    server = ServerThread()
    (port,) = server.start(lambda: [(web.Application(), 0)])
    server.stop(linger_s=0.0)  # a port nobody listens on any more
    scenario = scenario_from_dict({**TWO_LAYERS, "duration_s": 5.0})
    external = ExternalControllers({"area/1/0": f"ws://127.0.0.1:{port}/"})
    with pytest.raises(
        AttachError, match=f"cannot reach the controller of area/1/0 at ws://127.0.0.1:{port}/"
    ):
        run_scenario(scenario, tmp_path / "x", attachments=[external], workers=1)
    external = ExternalControllers({"area/2/0": f"ws://127.0.0.1:{port}/"})
    with pytest.raises(AttachError, match="no controller area/2/0 .*area/1/0"):
        run_scenario(scenario, tmp_path / "y", attachments=[external], workers=1)
    assert threading.active_count() < 50  # nothing piles up


@pytest.mark.slow
def test_the_example_controller_in_lockstep_gives_the_built_in_bytes(tmp_path):
    """tools/least_squares_controller.py, a process of its own, at the top of the three-layer
    network for 300 s: the same bytes as the built-in controller, file by file."""
    scenario = with_overrides(
        load_scenario(ROOT / "scenarios" / "three_layers.yaml"), {"duration_s": 300.0}
    )
    process = subprocess.Popen(
        [sys.executable, str(ROOT / "tools" / "least_squares_controller.py"), "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()  # type: ignore[union-attr]
        url = line.split()[-1]
        assert url.startswith("ws://127.0.0.1:")
        external = ExternalControllers({"area/1/0": url})
        run_scenario(scenario, tmp_path / "outside", attachments=[external])
        assert external.links["area/1/0"].exchanges > 0
        assert external.links["area/1/0"].lost is None
    finally:
        process.terminate()
        process.wait(10)
    run_scenario(scenario, tmp_path / "built-in")
    _same_bytes(tmp_path / "built-in", tmp_path / "outside")


def _same_bytes(a: Path, b: Path) -> None:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert len(files) > 3
    for name in files:
        if name == Path("summary.json"):
            sa, sb = (json.loads((d / name).read_text()) for d in (a, b))
            sa.pop("wall_s"), sb.pop("wall_s")
            assert sa == sb
        else:
            assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.slow
def test_an_outside_controller_in_a_paced_run_answers_in_real_time(tmp_path):
    scenario = scenario_from_dict({**TWO_LAYERS, "duration_s": 30.0})
    fake = ScriptedController(good=10**9, then="die")
    try:
        external = ExternalControllers({"area/1/0": fake.url})
        outcome = run_scenario(scenario, tmp_path / "p", speed=10.0, attachments=[external])
    finally:
        fake.server.stop(linger_s=0.0)
    assert outcome.summary["emulated_s"] == 30.0
    assert fake.answered >= 20 and external.links["area/1/0"].lost is None
    assert not (tmp_path / "p" / "events.jsonl").exists()  # nothing went wrong
    power = read_table(tmp_path / "p" / "power").to_pandas()
    sums = power[(power["cluster"] >= 0) & (power["t_s"] >= 5)].groupby("t_s")["limit_w"].sum()
    assert (abs(sums - 120 * 1080.0) < 4.0).all()  # the supply, shared out

"""Upper controllers replaced by outside processes over WebSocket (``emu run --controller
area/1/0=ws://...``; the message schema is in docs/live.md).

The run is the client: at start it connects to each outside controller and says ``hello``;
at every allocation instant of that controller it sends the ``reports`` (what each child is
counted at, as the built-in controller would use them) and waits for the ``limits``, which it
sends down the backbone as the built-in controller would. The wait freezes emulated time (it
runs in the loop's executor: ``emu.kernel.clock``), so a virtual-time run goes in lockstep and
stays deterministic: the same controller gives the same bytes. A paced run waits the same way,
in real time.

A controller that answers garbage, does not answer within ``answer_timeout_s`` (wall), or
closes the connection is lost: the connection is closed with the reason (code 1008, policy
violation, for garbage), a ``controller`` event is recorded, and from then on the node sends
no limits: its children keep their last ones, and a cluster controller below it falls back to
its fail-safe share after ``failsafe.parent_timeout_periods`` (docs/faults.md).
"""

from __future__ import annotations

import asyncio
import json
import math
import re
from collections.abc import Iterable
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from typing import Any

import aiohttp

from devices.area_controller import AreaController
from emu.live.threads import ServerThread
from emu.run.attach import Attached, AttachError
from emu.run.watch import Event

VERSION = 1
NODE = re.compile(r"^area/\d+/\d+$")
ANSWER_TIMEOUT_S = 10.0
CONNECT_TIMEOUT_S = 5.0
POLICY_VIOLATION = 1008  # RFC 6455: a message that violates the protocol
GOING_AWAY = 1001


def parse_controllers(specs: Iterable[str]) -> dict[str, str]:
    """``NODE=URL`` pairs (``area/1/0=ws://127.0.0.1:9000/``) as {node: url}."""
    out: dict[str, str] = {}
    for spec in specs:
        node, sep, url = spec.partition("=")
        if not sep or not NODE.match(node):
            raise ValueError(f"{spec!r}: expected NODE=URL with NODE area/L/I (area/1/0: the top)")
        if not url.startswith(("ws://", "wss://", "http://", "https://")):
            raise ValueError(f"{spec!r}: the URL must be ws:// (or wss://)")
        if node in out:
            raise ValueError(f"{node} is given twice")
        out[node] = url
    return out


def _w(value: float) -> float | None:
    """Watts as JSON: no limit (infinite) is null."""
    return None if value == math.inf else value


def reports_message(node: AreaController, counted: list[float]) -> dict[str, Any]:
    """What a controller gets at an allocation instant: its limit and its children's reports."""
    return {
        "type": "reports",
        "node": node.name,
        "period": node.period,
        "t_s": node.loop.time(),
        "limit_w": _w(node.limit_w),
        "children": [
            {
                "child": c,
                "counted_w": w,
                "consumed_w": node.consumed[c],
                "demand_w": node.demand[c],
                "houses": node.houses[c],
                "reported": node.reported[c],
                "heard_period": node.heard_period[c],
            }
            for c, w in zip(node.children, counted, strict=True)
        ],
    }


class Garbage(ValueError):
    """An answer that does not follow the protocol (the reason is the message)."""


def parse_limits(text: Any, node: str, period: int, children: int) -> list[float]:
    """The limits of a ``limits`` answer, or `Garbage` saying what is wrong with it."""
    if not isinstance(text, str):
        raise Garbage("expected a text message with a JSON object")
    try:
        answer = json.loads(text)
    except (ValueError, RecursionError):
        raise Garbage("not JSON") from None
    if not isinstance(answer, dict) or answer.get("type") != "limits":
        raise Garbage('expected {"type": "limits", ...}')
    if answer.get("node", node) != node:
        raise Garbage(f"limits for {answer.get('node')!r}, not {node!r}")
    if answer.get("period") != period or isinstance(answer.get("period"), bool):
        raise Garbage(f"limits for period {answer.get('period')!r}, expected {period}")
    limits = answer.get("limits_w")
    if not isinstance(limits, list) or len(limits) != children:
        raise Garbage(f"limits_w must be a list of {children} numbers")
    out = []
    for w in limits:
        if w is None:
            out.append(math.inf)
        elif isinstance(w, bool) or not isinstance(w, int | float) or not 0 <= w < 1e15:
            raise Garbage(f"limits_w: {w!r} is not a number of watts in [0, 1e15)")
        else:
            out.append(float(w))
    return out


@dataclass
class _Link:
    """One outside controller and the connection to it (on the client thread's loop)."""

    node: str
    url: str
    ws: aiohttp.ClientWebSocketResponse | None = None
    lost: str | None = None  # why it was lost
    exchanges: int = 0


class ExternalControllers:
    """An attachment: the named upper controllers allocate from outside."""

    def __init__(self, targets: dict[str, str], answer_timeout_s: float = ANSWER_TIMEOUT_S):
        self.links = {node: _Link(node, url) for node, url in targets.items()}
        self.answer_timeout_s = answer_timeout_s
        self.client = ServerThread(name="emu-controllers")  # a loop thread serving nothing
        self.session: aiohttp.ClientSession | None = None
        self.record = lambda event: None

    def attach(self, run: Attached) -> None:
        nodes = {n.name: n for n in run.upper.nodes} if run.upper is not None else {}
        for name in self.links:
            if name not in nodes:
                known = ", ".join(nodes) or "none: one cluster has no layer above it"
                raise AttachError(f"--controller: no controller {name} (the run has {known})")
        self.record = run.record
        self.client.start(lambda: [])
        try:
            self.client.call(self._connect_all(nodes)).result()
        except (aiohttp.ClientError, OSError, TimeoutError) as error:
            self.detach()
            raise AttachError(f"--controller: {error}") from None
        for name, link in self.links.items():
            nodes[name].allocator = self._allocator(link)

    async def _connect_all(self, nodes: dict[str, AreaController]) -> None:
        self.session = aiohttp.ClientSession()
        for name, link in self.links.items():
            try:
                link.ws = await self.session.ws_connect(
                    link.url, timeout=aiohttp.ClientWSTimeout(ws_close=2.0), heartbeat=None,
                    max_msg_size=1 << 20,
                )  # fmt: skip
            except (aiohttp.ClientError, OSError, TimeoutError) as error:
                raise OSError(
                    f"cannot reach the controller of {name} at {link.url}: {error}"
                ) from None
            node = nodes[name]
            await link.ws.send_json(
                {
                    "type": "hello",
                    "version": VERSION,
                    "node": name,
                    "layer": node.layer,
                    "children": node.children,
                    "period_s": node.period_s,
                    "offset_s": node.offset_s,
                }
            )

    def _allocator(self, link: _Link):
        async def allocate(node: AreaController, counted: list[float]) -> list[float] | None:
            if link.lost is not None:
                return None
            message = reports_message(node, counted)
            loop = asyncio.get_running_loop()
            # In the executor: emulated time stands still until the answer (lockstep).
            answer = await loop.run_in_executor(None, self._exchange, link, message)
            if isinstance(answer, str):
                link.lost = answer
                self.record(
                    Event(
                        node.loop.time(),
                        "controller",
                        f"the outside controller of {link.node} is lost ({answer}): its "
                        f"children keep their last limits",
                        {"node": link.node, "url": link.url, "reason": answer},
                    )
                )
                return None
            return answer

        return allocate

    def _exchange(self, link: _Link, message: dict[str, Any]) -> list[float] | str:
        """(In an executor thread.) The limits, or why the controller is lost."""
        future = self.client.call(self._ask(link, message))
        try:
            return future.result(self.answer_timeout_s + CONNECT_TIMEOUT_S)
        except FutureTimeout:
            future.cancel()
            return f"no answer within {self.answer_timeout_s:g} s"

    async def _ask(self, link: _Link, message: dict[str, Any]) -> list[float] | str:
        ws = link.ws
        assert ws is not None
        try:
            await ws.send_str(json.dumps(message, allow_nan=False))
            reply = await ws.receive(timeout=self.answer_timeout_s)
        except TimeoutError:
            await ws.close(code=POLICY_VIOLATION, message=b"no answer in time")
            return f"no answer within {self.answer_timeout_s:g} s"
        except (aiohttp.ClientError, ConnectionError, RuntimeError) as error:
            return f"the connection failed: {error or type(error).__name__}"
        if reply.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSING,
                          aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):  # fmt: skip
            return f"the controller closed the connection (code {ws.close_code})"
        try:
            limits = parse_limits(
                reply.data if reply.type == aiohttp.WSMsgType.TEXT else None,
                link.node,
                message["period"],
                len(message["children"]),
            )
        except Garbage as error:
            await ws.close(code=POLICY_VIOLATION, message=str(error)[:120].encode())
            return f"garbage: {error}"
        link.exchanges += 1
        return limits

    def detach(self) -> None:
        if self.client.thread.is_alive():
            self.client.call(self._close()).result(10)
            self.client.stop(linger_s=0.0)

    async def _close(self) -> None:
        for link in self.links.values():
            if link.ws is not None and not link.ws.closed:
                await link.ws.close(code=GOING_AWAY, message=b"the run has ended")
        if self.session is not None:
            await self.session.close()

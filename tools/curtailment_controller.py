"""An outside bottom-layer controller for `emu run --controller cluster/K=URL` (docs/live.md):
the paper's curtailment (section 2.2): the fewest curtailable loads off, lowest priority
first, so that the cluster's demand fits its limit, N_off = argmin (P^s - P_kept)^2 subject to
P_kept <= P^s, on the houses' reports the run sends; the answer is a hold mask per house.

    python tools/curtailment_controller.py --port 9001   # prints ws://127.0.0.1:9001/
    emu run scenarios/three_layers.yaml --controller cluster/3=ws://127.0.0.1:9001/
"""

import argparse
import json
import socket

from aiohttp import web


def mw(watts: float) -> int:  # as the run's rule counts: integer milliwatts
    return int(round(watts * 1000))


def curtail(houses: list[dict], limit: float | None, rotation: int, hold_idle: bool,
            by_house: bool) -> list[int]:  # fmt: skip
    masks = [0] * len(houses)
    if limit is None or not houses:  # no limit: nothing off
        return masks
    excess = sum(mw(h["demand_w"]) for h in houses) - mw(min(limit, 1e15))
    n, width = len(houses), max(len(h["loads_w"]) for h in houses)
    places = [(rotation + q) % n for q in range(n)]  # ties between houses: rotated
    if by_house:  # each house's loads in its shed order, house after house
        order = [(j, r) for j in places for r in range(width)]
    else:  # every house's first load to shed, then every second one, ...
        order = [(j, r) for r in range(width) for j in places]
    off = 0
    for j, r in order:
        if off >= excess:  # the demand fits: the fewest loads are off
            break
        if r < len(houses[j]["loads_w"]):
            demanded = houses[j]["demanded"][r]
            masks[j] |= (demanded or hold_idle) << r
            off += mw(houses[j]["loads_w"][r]) if demanded else 0
    return masks


async def controller(request: web.Request) -> web.WebSocketResponse:
    ws = web.WebSocketResponse(max_msg_size=1 << 24)
    await ws.prepare(request)
    hello: dict = {}
    async for message in ws:
        m = json.loads(message.data)
        if m["type"] == "hello":
            hello = m
        elif m["type"] == "reports":
            by_house = hello["shed_order"] == "house"
            masks = curtail(m["houses"], m["limit_w"], m["rotation"], hello["hold_idle"], by_house)
            await ws.send_json(
                {"type": "commands", "node": m["node"], "decision": m["decision"], "masks": masks}
            )
    return ws


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=9001, help="0: any free port")
    args = parser.parse_args()
    app = web.Application()
    app.router.add_get("/", controller)
    sock = socket.create_server((args.host, args.port))
    print(f"listening on ws://{args.host}:{sock.getsockname()[1]}/", flush=True)
    web.run_app(app, sock=sock, print=None)


if __name__ == "__main__":
    main()

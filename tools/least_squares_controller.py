"""An outside controller for `emu run --controller NODE=URL` (docs/live.md): the paper's
least-squares allocation (section 2.2), argmin sum (P^s_i - P^c_i)^2 subject to
sum P^s_i = P^s and P^s_i >= 0, by water-filling, on the reports the run sends.

    python tools/least_squares_controller.py --port 9000   # prints ws://127.0.0.1:9000/
    emu run scenarios/three_layers.yaml --controller area/1/0=ws://127.0.0.1:9000/
"""

import argparse
import json
import socket

from aiohttp import web


def allocate(counted: list[float], limit: float | None) -> list[float | None]:
    if limit is None:  # no limit above: none below
        return [None] * len(counted)
    total, theta = 0.0, 0.0
    for rho, u in enumerate(sorted(counted, reverse=True), start=1):
        total += u
        t = (total - limit) / rho
        if rho > 1 and u <= t:
            break
        theta = t
    return [max(c - theta, 0.0) for c in counted]


async def controller(request: web.Request) -> web.WebSocketResponse:
    ws = web.WebSocketResponse(max_msg_size=1 << 20)
    await ws.prepare(request)
    async for message in ws:
        m = json.loads(message.data)
        if m["type"] == "reports":
            counted = [c["counted_w"] for c in m["children"]]
            limits = allocate(counted, m["limit_w"])
            await ws.send_json(
                {"type": "limits", "node": m["node"], "period": m["period"], "limits_w": limits}
            )
    return ws


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=9000, help="0: any free port")
    args = parser.parse_args()
    app = web.Application()
    app.router.add_get("/", controller)
    sock = socket.create_server((args.host, args.port))
    print(f"listening on ws://{args.host}:{sock.getsockname()[1]}/", flush=True)
    web.run_app(app, sock=sock, print=None)


if __name__ == "__main__":
    main()

"""A rosbridge v2 protocol server (websockets) that emulates a Baxter, for tests and demos.

Handles the operations a roslibpy client sends: ``advertise``, ``unadvertise``,
``publish``, ``subscribe``, ``unsubscribe``, ``call_service`` (answered with
``service_response``), ``advertise_service`` / ``unadvertise_service`` and the
``service_response`` of a client-provided service.  Published Baxter messages are checked
field by field against the project's ``baxter_core_msgs`` definitions; mismatches are kept
in :attr:`RosbridgeServer.protocol_errors`.

Usage: ``python -m robot_emulator.rosbridge_server --port 9090``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import threading
from collections import defaultdict

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from robot.baxter_msgs import fields
from robot_emulator.baxter import FakeBaxter

__all__ = ["RosbridgeServer", "main"]

LOG = logging.getLogger(__name__)
BUILTIN_FIELDS = {
    "std_msgs/Bool": {"data"},
    "std_msgs/Float64": {"data"},
    "std_msgs/String": {"data"},
    "std_msgs/Empty": set(),
}
CAMERA_HZ = 10.0
START_TIMEOUT_S = 5.0


def _expected_fields(msg_type: str) -> set[str] | None:
    if msg_type in BUILTIN_FIELDS:
        return BUILTIN_FIELDS[msg_type]
    if msg_type.startswith("baxter_core_msgs/"):
        f = fields(msg_type)
        return set(f) if isinstance(f, dict) else None
    return None


class RosbridgeServer:
    """Serve rosbridge v2 on ``ws://host:port`` in a background thread (``port=0``: any free port)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, baxter: FakeBaxter | None = None) -> None:
        self.host, self.port = host, port
        self.baxter = baxter or FakeBaxter()
        self.baxter.publish = self.publish_from_robot
        self.protocol_errors: list[str] = []
        self.ops: defaultdict[str, int] = defaultdict(int)
        self.types: dict[str, str] = {}
        self._subs: defaultdict[str, dict[ServerConnection, str]] = defaultdict(dict)
        self._client_services: dict[str, ServerConnection] = {}
        self._pending: dict[str, asyncio.Future] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._thread_main, name="rosbridge-server", daemon=True)
        self._camera_topics = {f"/cameras/{limb}_hand_camera/image": limb for limb in ("left", "right")}
        self.connections: set[ServerConnection] = set()

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> RosbridgeServer:
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise RuntimeError("rosbridge test server did not start")
        self.baxter.start()
        return self

    def stop(self) -> None:
        self.baxter.stop()
        if self._loop and self._stop:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(START_TIMEOUT_S)

    def drop_clients(self) -> None:
        """Close every client connection (to test reconnects)."""
        if self._loop:
            for ws in list(self.connections):
                asyncio.run_coroutine_threadsafe(ws.close(), self._loop)

    def __enter__(self) -> RosbridgeServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _thread_main(self) -> None:
        asyncio.run(self._serve())

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(self._handler, self.host, self.port) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            camera = asyncio.create_task(self._camera_loop())
            await self._stop.wait()
            camera.cancel()

    # --- server -> clients -----------------------------------------------------------------------
    def publish_from_robot(self, topic: str, msg_type: str, msg: dict) -> None:
        """Thread-safe: deliver a message on ``topic`` to its subscribers."""
        if self._loop is None or not self._subs.get(topic):
            return
        self.types.setdefault(topic, msg_type)
        self._loop.call_soon_threadsafe(self._fanout, topic, msg, None)

    def _fanout(self, topic: str, msg: dict, sender: ServerConnection | None) -> None:
        data = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for ws in list(self._subs.get(topic, {})):
            if ws is not sender:
                asyncio.ensure_future(self._send_raw(ws, data))

    async def _send_raw(self, ws: ServerConnection, data: str) -> None:
        with contextlib.suppress(ConnectionClosed):
            await ws.send(data)

    async def _camera_loop(self) -> None:
        while True:
            await asyncio.sleep(1.0 / CAMERA_HZ)
            for topic, limb in self._camera_topics.items():
                if self._subs.get(topic):
                    self.types.setdefault(topic, "sensor_msgs/Image")
                    self._fanout(topic, self.baxter.camera_image(limb), None)

    # --- clients -> server -----------------------------------------------------------------------
    async def _handler(self, ws: ServerConnection) -> None:
        self.connections.add(ws)
        try:
            async for raw in ws:
                try:
                    msg = json.loads(raw)
                    await self._dispatch(ws, msg)
                except (ValueError, KeyError, TypeError) as e:
                    self.protocol_errors.append(f"bad message {str(raw)[:200]!r}: {e!r}")
        except ConnectionClosed:
            pass
        finally:
            self.connections.discard(ws)
            for subs in self._subs.values():
                subs.pop(ws, None)
            for name in [n for n, c in self._client_services.items() if c is ws]:
                del self._client_services[name]

    async def _dispatch(self, ws: ServerConnection, msg: dict) -> None:
        op = msg["op"]
        self.ops[op] += 1
        handler = {
            "advertise": self._op_advertise,
            "unadvertise": self._op_noop,
            "publish": self._op_publish,
            "subscribe": self._op_subscribe,
            "unsubscribe": self._op_unsubscribe,
            "call_service": self._op_call_service,
            "advertise_service": self._op_advertise_service,
            "unadvertise_service": self._op_unadvertise_service,
            "service_response": self._op_service_response,
        }.get(op)
        if handler is None:
            self.protocol_errors.append(f"unsupported op {op!r}")
            return
        await handler(ws, msg)

    def _check_type(self, topic: str, msg_type: str | None) -> None:
        known = self.types.get(topic)
        if msg_type and known and known != msg_type:
            self.protocol_errors.append(f"{topic}: type {msg_type} but the robot uses {known}")
        elif msg_type:
            self.types.setdefault(topic, msg_type)

    async def _op_noop(self, ws: ServerConnection, msg: dict) -> None:
        return None

    async def _op_advertise(self, ws: ServerConnection, msg: dict) -> None:
        self._check_type(msg["topic"], msg["type"])

    async def _op_publish(self, ws: ServerConnection, msg: dict) -> None:
        topic, body = msg["topic"], msg["msg"]
        mtype = self.types.get(topic)
        if mtype is None:
            self.protocol_errors.append(f"publish on {topic} without advertise")
        else:
            expected = _expected_fields(mtype)
            if expected is not None and set(body) != expected:
                self.protocol_errors.append(f"{topic} ({mtype}): fields {sorted(body)} != {sorted(expected)}")
                return
        handler = self.baxter.handles().get(topic)
        if handler is not None:
            await asyncio.get_running_loop().run_in_executor(None, handler, body)
        self._fanout(topic, body, ws)

    async def _op_subscribe(self, ws: ServerConnection, msg: dict) -> None:
        self._check_type(msg["topic"], msg.get("type"))
        self._subs[msg["topic"]][ws] = msg.get("id", "")

    async def _op_unsubscribe(self, ws: ServerConnection, msg: dict) -> None:
        self._subs[msg["topic"]].pop(ws, None)

    async def _op_advertise_service(self, ws: ServerConnection, msg: dict) -> None:
        self._client_services[msg["service"]] = ws

    async def _op_unadvertise_service(self, ws: ServerConnection, msg: dict) -> None:
        self._client_services.pop(msg["service"], None)

    async def _op_service_response(self, ws: ServerConnection, msg: dict) -> None:
        fut = self._pending.pop(msg.get("id", ""), None)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    async def _op_call_service(self, ws: ServerConnection, msg: dict) -> None:
        name, call_id = msg["service"], msg.get("id", "")
        reply = {"op": "service_response", "service": name, "id": call_id}
        handler = self.baxter.services().get(name)
        if handler is not None:
            try:
                values = await asyncio.get_running_loop().run_in_executor(None, handler, msg.get("args", {}))
                reply.update(values=values, result=True)
            except (KeyError, TypeError, ValueError) as e:
                reply.update(values=f"service {name} failed: {e!r}", result=False)
        elif name in self._client_services:
            fut = asyncio.get_running_loop().create_future()
            fwd_id = f"fwd:{id(fut)}"
            self._pending[fwd_id] = fut
            await self._client_services[name].send(json.dumps({**msg, "id": fwd_id}))
            resp = await fut
            reply.update(values=resp.get("values"), result=resp.get("result", True))
        else:
            reply.update(values=f"Service {name} does not exist", result=False)
        await self._send_raw(ws, json.dumps(reply))


def main(argv: list[str] | None = None) -> int:
    """Run the emulated Baxter's rosbridge until interrupted."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=9090)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    server = RosbridgeServer(args.host, args.port).start()
    print(f"emulated Baxter rosbridge on ws://{args.host}:{server.port}", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A Foxglove WebSocket protocol client written from the protocol's specification on the plain
``websockets`` library (a test dependency): nothing of the Foxglove SDK the bridge is built on,
so the tests and the benchmark see the bridge as Foxglove (or any other client) does.

``python -m experiment_runner.foxglove_client PORT``: a client that subscribes to every channel
and reads until the server goes, then prints how many messages it got (the benchmark's client).
"""
import contextlib
import json
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

# The protocol's two names: the specification's and the SDK's (0.30); the same messages. The
# bridge accepts a client offering either, or both (experiment_runner.foxglove_gate).
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA, SERVICE_CALL_RESPONSE = 0x01, 0x03
SERVICE_CALL_REQUEST = 0x02


class ProtocolClient:
    def __init__(self, port: int, timeout_s: float = 30.0,
                 subprotocols: list[str] | None = None, ssl_context=None) -> None:
        """``subprotocols``: what the client offers (default: both names); with
        ``ssl_context``, wss://."""
        deadline = time.monotonic() + timeout_s
        self._stack = contextlib.ExitStack()
        while True:
            try:
                self.ws = self._stack.enter_context(connect(
                    f"{'wss' if ssl_context else 'ws'}://127.0.0.1:{port}",
                    subprotocols=SUBPROTOCOLS if subprotocols is None else subprotocols,
                    max_size=None, open_timeout=5, ssl=ssl_context))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.services: dict[str, dict] = {}  # name -> advertised service
        self.messages: dict[int, list[tuple[int, bytes]]] = {}  # subscription -> (time, data)
        self.json_ops: list[dict] = []
        self._next_id = 0

    def close(self) -> None:
        self._stack.close()

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    def send(self, op: str, **fields) -> None:
        self.ws.send(json.dumps({"op": op, **fields}))

    def pump(self, timeout_s: float = 0.1) -> None:
        """Read and sort what the server sent within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(frame, bytes):
                self._binary(frame)
            else:
                self._json(json.loads(frame))

    def _json(self, message: dict) -> None:
        op = message["op"]
        if op == "serverInfo":
            self.server_info = message
        elif op == "advertise":
            self.channels.update({c["topic"]: c for c in message["channels"]})
        elif op == "advertiseServices":
            self.services.update({s["name"]: s for s in message["services"]})
        self.json_ops.append(message)

    def _binary(self, frame: bytes) -> None:
        if frame[0] == MESSAGE_DATA:
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.setdefault(subscription, []).append((log_time, frame[13:]))
        elif frame[0] == SERVICE_CALL_RESPONSE:
            service, call, length = struct.unpack_from("<III", frame, 1)
            self.json_ops.append({"op": "serviceCallResponse", "callId": call,
                                  "encoding": frame[13:13 + length].decode(),
                                  "payload": frame[13 + length:]})

    def wait_for(self, predicate, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while not (found := predicate()):
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self.pump()
        return found

    def reply(self, op: str, timeout_s: float = 20.0, **match) -> dict:
        """The first message of ``op`` whose fields match ``match`` (consumed)."""
        def find():
            for message in self.json_ops:
                if message["op"] == op and all(message.get(k) == v for k, v in match.items()):
                    self.json_ops.remove(message)
                    return message
            return None
        return self.wait_for(find, timeout_s, f"{op} {match}")

    def subscribe(self, topic: str) -> int:
        subscription = self._id()
        self.send("subscribe", subscriptions=[{"id": subscription,
                                               "channelId": self.channels[topic]["id"]}])
        return subscription

    def get_parameters(self, names: list[str]) -> dict:
        request = f"get-{self._id()}"
        self.send("getParameters", parameterNames=names, id=request)
        return {p["name"]: p["value"]
                for p in self.reply("parameterValues", id=request)["parameters"]}

    def set_parameters(self, values: dict) -> dict:
        request = f"set-{self._id()}"
        self.send("setParameters", parameters=[{"name": n, "value": v}
                                               for n, v in values.items()], id=request)
        return {p["name"]: p["value"]
                for p in self.reply("parameterValues", id=request)["parameters"]}

    def call_service(self, name: str, payload: bytes) -> dict:
        call = self._id()
        encoding = b"cdr"
        self.ws.send(struct.pack("<BIII", SERVICE_CALL_REQUEST, self.services[name]["id"], call,
                                 len(encoding)) + encoding + payload)
        return self.wait_for(lambda: next(
            (m for m in self.json_ops if m.get("callId") == call and m["op"] in (
                "serviceCallResponse", "serviceCallFailure")), None), 20, f"call {call}")


# Foxglove's own TypeScript client (@foxglove/ws-protocol), installed by `make venv` where npm is.
NODE_MODULES = Path(sys.prefix) / "node" / "node_modules"
WS_PROTOCOL_SCRIPT = Path(__file__).resolve().parents[1] / "tests/live/js/ws_protocol_client.js"


def ws_protocol_missing() -> str | None:
    """Why @foxglove/ws-protocol's client cannot run here, or None."""
    if shutil.which("node") is None:
        return "node is not installed"
    if not (NODE_MODULES / "@foxglove/ws-protocol/package.json").is_file():
        return f"@foxglove/ws-protocol is not in {NODE_MODULES} (make venv installs it with npm)"
    if not WS_PROTOCOL_SCRIPT.is_file():
        return f"{WS_PROTOCOL_SCRIPT} is missing (not a source checkout)"
    return None


def start_ws_protocol_client(port: int, topics: list[str], min_messages: int = 1,
                             timeout_s: float = 30.0, subprotocol: str | None = None,
                             ) -> subprocess.Popen:
    """@foxglove/ws-protocol's FoxgloveClient, subscribed to ``topics``; its JSON result is the
    one line it prints (``ws_protocol_result``)."""
    command = ["node", str(WS_PROTOCOL_SCRIPT), f"ws://127.0.0.1:{port}", ",".join(topics),
               str(min_messages), str(timeout_s)] + ([subprotocol] if subprotocol else [])
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "NODE_PATH": str(NODE_MODULES)})


def ws_protocol_result(process: subprocess.Popen, timeout_s: float) -> dict:
    out, err = process.communicate(timeout=timeout_s)
    lines = out.strip().splitlines()
    if not lines:
        raise AssertionError(f"the ws-protocol client printed nothing; stderr: {err}")
    result = json.loads(lines[-1])
    result["returncode"] = process.returncode
    return result


def main(argv: list[str] | None = None) -> int:
    client = ProtocolClient(int((sys.argv[1:] if argv is None else argv)[0]))
    client.wait_for(lambda: client.channels, 30, "channels")
    for topic in client.channels:
        client.subscribe(topic)
    try:
        while True:
            client.pump(1.0)
    except ConnectionClosed:
        pass
    print(sum(len(m) for m in client.messages.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

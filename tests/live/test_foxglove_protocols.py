"""Both names of the Foxglove WebSocket protocol, on the bridge's own server (the runner's, the
standalone bridge's and the player's are all a FoxgloveBridge): a client offering only
``foxglove.websocket.v1`` (as @foxglove/ws-protocol's FoxgloveClient, older Lichtblick and
Foxglove do), only ``foxglove.sdk.v1``, or both, connects and is served; one offering neither is
refused by the SDK, as before."""
import base64
import time

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from experiment_runner.foxglove_bridge import FoxgloveBridge, free_port
from experiment_runner.foxglove_client import (
    ProtocolClient,
    start_ws_protocol_client,
    ws_protocol_missing,
    ws_protocol_result,
)
from experiment_runner.foxglove_gate import (
    LEGACY_SUBPROTOCOL,
    SDK_SUBPROTOCOL,
    offered_subprotocols,
    rewrite_request,
    rewrite_response,
)

REQUEST = (b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
           b"Sec-WebSocket-Key: a2V5\r\nSec-WebSocket-Version: 13\r\n")


def test_only_a_request_offering_the_old_name_alone_is_rewritten():
    old_only = REQUEST + b"sec-websocket-protocol: foxglove.websocket.v1\r\n\r\n"
    rewritten, answer_as = rewrite_request(old_only)
    assert answer_as == LEGACY_SUBPROTOCOL
    assert offered_subprotocols(rewritten) == [SDK_SUBPROTOCOL]
    assert rewritten.startswith(REQUEST) and rewritten.endswith(b"\r\n\r\n")
    assert rewritten.count(b"\r\n\r\n") == 1
    split = REQUEST + (b"Sec-WebSocket-Protocol: x.v2\r\nSec-WebSocket-Protocol: "
                       b"foxglove.websocket.v1\r\n\r\n")
    assert offered_subprotocols(split) == ["x.v2", LEGACY_SUBPROTOCOL]
    assert offered_subprotocols(rewrite_request(split)[0]) == [SDK_SUBPROTOCOL]
    for unchanged in (REQUEST + b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n",
                      REQUEST + b"Sec-WebSocket-Protocol: foxglove.websocket.v1, "
                                b"foxglove.sdk.v1\r\n\r\n",
                      REQUEST + b"Sec-WebSocket-Protocol: other.v1\r\n\r\n",
                      REQUEST + b"\r\n"):
        assert rewrite_request(unchanged) == (unchanged, None)
    switching = (b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
                 b"sec-websocket-protocol: foxglove.sdk.v1\r\n\r\n")
    assert offered_subprotocols(rewrite_response(switching, LEGACY_SUBPROTOCOL)) == [
        LEGACY_SUBPROTOCOL]
    assert rewrite_response(switching, None) == switching
    refused = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 3\r\n\r\n"
    assert rewrite_response(refused, LEGACY_SUBPROTOCOL) == refused


@pytest.fixture
def bridge():
    bridge = FoxgloveBridge({"/chatter": "std_msgs/msg/String"}, free_port())
    yield bridge
    bridge.close()


@pytest.mark.parametrize(("offered", "selected"), [
    ([LEGACY_SUBPROTOCOL], LEGACY_SUBPROTOCOL),
    ([SDK_SUBPROTOCOL], SDK_SUBPROTOCOL),
    ([LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL], SDK_SUBPROTOCOL),
    ([SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL], SDK_SUBPROTOCOL)])
def test_a_client_offering_either_name_or_both_is_served(bridge, offered, selected):
    client = ProtocolClient(bridge.port, subprotocols=offered)
    try:
        assert client.ws.subprotocol == selected
        client.wait_for(lambda: "/chatter" in client.channels, 10, "the channel")
        assert client.server_info["op"] == "serverInfo"
        subscription = client.subscribe("/chatter")
        data = b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"

        def relayed() -> bool:
            bridge.relay("/chatter", data, 42)
            return bool(client.messages.get(subscription))
        client.wait_for(relayed, 10, "a message")
        assert client.messages[subscription][0] == (42, data)
        client.send("unsubscribe", subscriptionIds=[subscription])
        client.pump(0.2)
    finally:
        client.close()


def test_a_client_offering_neither_name_is_refused(bridge):
    with pytest.raises(InvalidStatus) as refused:
        ProtocolClient(bridge.port, subprotocols=["other.v1"])
    assert refused.value.response.status_code == 400
    assert b"sec-websocket-protocol" in refused.value.response.body


def test_a_taken_port_is_refused_in_one_line(bridge):
    with pytest.raises(RuntimeError, match=f"cannot listen on 127.0.0.1:{bridge.port}: "):
        FoxgloveBridge({"/chatter": "std_msgs/msg/String"}, bridge.port)


def test_a_client_that_leaves_is_forgotten(bridge):
    clients = [ProtocolClient(bridge.port, subprotocols=[LEGACY_SUBPROTOCOL]) for _ in range(3)]
    for client in clients:
        client.wait_for(lambda c=client: c.channels, 10, "the channel")
        client.close()
    deadline = time.monotonic() + 10
    while bridge.gate._open and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not bridge.gate._open


@pytest.mark.parametrize("offered", [None, SDK_SUBPROTOCOL])
def test_foxgloves_own_client_connects_and_receives(bridge, offered):
    """@foxglove/ws-protocol 0.8.0's FoxgloveClient, offering its own SUPPORTED_SUBPROTOCOL
    (foxglove.websocket.v1) or the SDK's name: connected, subscribed, served, no error."""
    missing = ws_protocol_missing()
    if missing:
        pytest.skip(f"Foxglove's TypeScript client cannot run: {missing}")
    data = b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"
    client = start_ws_protocol_client(bridge.port, ["/chatter"], min_messages=5,
                                      subprotocol=offered)
    deadline = time.monotonic() + 40
    while client.poll() is None and time.monotonic() < deadline:
        bridge.relay("/chatter", data, 7_000_000)
        time.sleep(0.02)  # a publisher's period, not a wait for a condition
    result = ws_protocol_result(client, 10)
    assert result["returncode"] == 0, result
    assert result["subprotocol"] == (offered or LEGACY_SUBPROTOCOL), result
    assert result["errors"] == [], result
    received = result["messages"]["/chatter"]
    assert received["count"] >= 5 and received["encoding"] == "cdr"
    assert received["logTime"] == "7000000"
    assert base64.b64decode(received["data"]) == data


def test_an_ipv6_address_is_served():
    try:
        bridge = FoxgloveBridge({"/chatter": "std_msgs/msg/String"}, free_port(), host="::1")
    except RuntimeError as exc:
        pytest.skip(f"no IPv6 loopback here: {exc}")
    try:
        with connect(f"ws://[::1]:{bridge.port}", subprotocols=[LEGACY_SUBPROTOCOL],
                     open_timeout=5) as ws:
            assert ws.subprotocol == LEGACY_SUBPROTOCOL
            assert '"op":"serverInfo"' in ws.recv(timeout=5)
    finally:
        bridge.close()

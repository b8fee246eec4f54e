"""Control only where it is safe: the graph's parameters and services through the bridge on
the loopback address (as before), on any other only with --allow-control, and the bridge says
which at start; TLS with --certfile and --keyfile."""
import shutil
import ssl
import struct
import subprocess

import pytest
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import Trigger
from websockets.exceptions import InvalidMessage

from experiment_runner.foxglove_bridge import (
    VIEW_ONLY_NAME,
    FoxgloveBridge,
    control_decision,
    free_port,
    is_loopback,
    main,
)
from experiment_runner.foxglove_client import SERVICE_CALL_REQUEST, ProtocolClient
from experiment_runner.foxglove_gate import tls_context

GAIN = "/test_probe.gain"


def test_only_loopback_addresses_get_control_without_asking():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not any(is_loopback(h) for h in ("0.0.0.0", "", "::", "192.168.1.20"))
    assert control_decision("127.0.0.1", False)[0]
    allowed, words = control_decision("0.0.0.0", False)
    assert not allowed and words.startswith("view only") and "--allow-control" in words
    assert control_decision("0.0.0.0", True) == (True, control_decision("0.0.0.0", True)[1])
    assert "anyone who reaches this port" in control_decision("192.168.1.20", True)[1]
    with pytest.raises(ValueError, match="--host no-such-host.invalid: "):
        is_loopback("no-such-host.invalid")


def test_bad_tls_files_and_hosts_end_in_one_line(capsys, tmp_path):
    assert main(["--certfile", str(tmp_path / "none.pem")]) == 2
    assert capsys.readouterr().err == ("foxglove-bridge: invalid arguments: --certfile and "
                                       "--keyfile go together\n")
    missing = str(tmp_path / "none.pem")
    assert main(["--certfile", missing, "--keyfile", missing]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"foxglove-bridge: TLS certificate {missing} / key {missing}: ")
    assert err.count("\n") == 1
    assert main(["--host", "no-such-host.invalid"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def _answer(client: ProtocolClient, call: int) -> dict:
    return client.wait_for(lambda: next((m for m in client.json_ops if m.get("callId") == call
                                         and m["op"] in ("serviceCallResponse",
                                                         "serviceCallFailure")), None),
                           20, f"an answer to call {call}")


@pytest.mark.graph
def test_a_bridge_off_loopback_refuses_parameters_and_services_without_allow_control(
        ros_graph):
    probe = ros_graph.probe
    probe.declare_parameter("gain", 1.0, ParameterDescriptor())
    calls = []

    def stop(request, response):
        calls.append(request)
        response.success, response.message = True, "stopped"
        return response
    probe.create_service(Trigger, "/platform/emergency_stop", stop)
    ports = {kind: free_port() for kind in ("view_only", "allowed")}
    bridges = {kind: ros_graph.start(f"bridge_{kind}", "experiment_runner", "foxglove_bridge",
                                     arguments=["--host", "0.0.0.0", "--port", str(port),
                                                "--cpu-priority", "normal"]
                                     + (["--allow-control"] if kind == "allowed" else []))
               for kind, port in ports.items()}

    view_only = ProtocolClient(ports["view_only"])
    try:
        view_only.wait_for(lambda: view_only.server_info, 30, "the server's info")
        assert view_only.server_info["name"] == VIEW_ONLY_NAME
        assert not {"parameters", "services"} & set(view_only.server_info["capabilities"])
        view_only.send("setParameters", parameters=[{"name": GAIN, "value": 2.0}], id="set")
        status = view_only.reply("status")
        assert "parameters" in status["message"], status
        view_only.ws.send(struct.pack("<BIII", SERVICE_CALL_REQUEST, 1, 7, 3) + b"cdr"
                          + serialize_message(Trigger.Request()))
        assert _answer(view_only, 7)["op"] == "serviceCallFailure"
        view_only.pump(0.5)
        assert not any(m["op"] == "parameterValues" for m in view_only.json_ops)
        assert not view_only.services
    finally:
        view_only.close()
    assert probe.get_parameter("gain").value == 1.0 and calls == []
    assert "view only: parameters and services are not offered on 0.0.0.0" in \
        bridges["view_only"].log_path.read_text(), bridges["view_only"].log_tail()

    allowed = ProtocolClient(ports["allowed"])
    try:
        allowed.wait_for(lambda: allowed.server_info, 30, "the server's info")
        assert {"parameters", "services"} <= set(allowed.server_info["capabilities"])
        assert allowed.set_parameters({GAIN: 2.0}) == {GAIN: 2.0}
        allowed.wait_for(lambda: "/platform/emergency_stop" in allowed.services, 10,
                         "the services")
        answer = allowed.call_service("/platform/emergency_stop",
                                      serialize_message(Trigger.Request()))
        assert answer["op"] == "serviceCallResponse", answer
        assert deserialize_message(answer["payload"], Trigger.Response).message == "stopped"
    finally:
        allowed.close()
    assert probe.get_parameter("gain").value == 2.0 and len(calls) == 1
    assert "--allow-control, anyone who reaches this port" in \
        bridges["allowed"].log_path.read_text(), bridges["allowed"].log_tail()


def test_tls(tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: no certificate to test TLS with")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-keyout", str(key), "-out", str(cert), "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    bridge = FoxgloveBridge({"/chatter": "std_msgs/msg/String"}, free_port(),
                            ssl_context=tls_context(str(cert), str(key)))
    try:
        trusting = ssl.create_default_context(cafile=str(cert))
        client = ProtocolClient(bridge.port, ssl_context=trusting,
                                subprotocols=["foxglove.websocket.v1"])
        try:
            client.wait_for(lambda: "/chatter" in client.channels, 10, "the channel over TLS")
        finally:
            client.close()
        with pytest.raises((InvalidMessage, OSError)):
            ProtocolClient(bridge.port, timeout_s=1)  # plain ws:// to a wss:// port
    finally:
        bridge.close()

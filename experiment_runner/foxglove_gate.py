"""The bridge's public port: both names of the Foxglove WebSocket protocol, and TLS.

foxglove-sdk 0.30 accepts the subprotocol ``foxglove.sdk.v1`` only: a client that offers
``foxglove.websocket.v1`` alone (``@foxglove/ws-protocol``'s ``FoxgloveClient``, Lichtblick up to
about 1.21, older Foxglove apps) gets HTTP 400 "Missing expected sec-websocket-protocol header".
The two names are one protocol (the SDK's messages are the ws-protocol specification's), and the
SDK has no option for the names it accepts (its handshake compares with one constant).

So the SDK's server listens on an ephemeral loopback port, and this gate on the public address.
For each connection the gate reads the HTTP upgrade request, and where the client offers
``foxglove.websocket.v1`` but not ``foxglove.sdk.v1``, it asks the SDK for ``foxglove.sdk.v1``
and answers the client with the name the client offered; every other request goes to the SDK
unchanged (a client offering neither name gets the SDK's 400). From then on it copies bytes
both ways, not frames: no WebSocket parsing, one ``recv_into`` and one ``sendall`` per chunk of
up to ``CHUNK`` bytes, which holds many messages when the client reads slower than the loop
writes (``benchmarks.foxglove``'s gate row measures the cost per message). A client that does not
read still cannot hold anything up: the gate stops reading from the SDK once that client's socket
is full, and the SDK then drops that client's oldest messages, as it does without the gate.

Why not another server library: ``websockets`` (or any Python server) would mean writing the
protocol's channels, subscriptions, parameters and services again, on every message in Python;
the gate is the least code that changes the one header the SDK will not accept.

With ``ssl_context`` the gate terminates TLS (``wss://``) and talks to the SDK in the clear over
loopback; a TLS connection is copied both ways by one thread (an SSL socket must not be used by
two at once).
"""
import contextlib
import select
import socket
import ssl
import sys
import threading
import time

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
SUBPROTOCOLS = (SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL)
CHUNK = 256 * 1024
HEAD_LIMIT = 64 * 1024  # bytes of an HTTP request or response head
HANDSHAKE_TIMEOUT_S = 10.0


def _lines(head: bytes) -> list[bytes]:
    return head[:-4].split(b"\r\n")  # the head without its blank line


def _is_protocol(line: bytes) -> bool:
    return line.split(b":", 1)[0].strip().lower() == b"sec-websocket-protocol"


def offered_subprotocols(head: bytes) -> list[str]:
    """The subprotocols an HTTP upgrade request offers, in its order (every header counted)."""
    return [name.strip() for line in _lines(head)[1:] if _is_protocol(line)
            for name in line.split(b":", 1)[1].decode("latin-1").split(",") if name.strip()]


def _with_protocol(head: bytes, name: str) -> bytes:
    lines = [line for line in _lines(head) if not _is_protocol(line)]
    return b"\r\n".join([*lines, f"Sec-WebSocket-Protocol: {name}".encode()]) + b"\r\n\r\n"


def rewrite_request(head: bytes) -> tuple[bytes, str | None]:
    """The request the SDK gets, and the subprotocol to answer the client with instead of the
    SDK's (None: the SDK's answer goes unchanged)."""
    offered = offered_subprotocols(head)
    if SDK_SUBPROTOCOL in offered or LEGACY_SUBPROTOCOL not in offered:
        return head, None
    return _with_protocol(head, SDK_SUBPROTOCOL), LEGACY_SUBPROTOCOL


def rewrite_response(head: bytes, answer_as: str | None) -> bytes:
    """The SDK's answer with ``answer_as`` as its subprotocol (only a 101 names one)."""
    if answer_as is None or not any(_is_protocol(line) for line in _lines(head)[1:]):
        return head
    return _with_protocol(head, answer_as)


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """An HTTP head (through its blank line) and what was read after it."""
    data = b""
    while b"\r\n\r\n" not in data:
        if len(data) > HEAD_LIMIT:
            raise ConnectionError("HTTP head too long")
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("closed during the handshake")
        data += chunk
    end = data.index(b"\r\n\r\n") + 4
    return data[:end], data[end:]


class SubprotocolGate:
    """Listens on ``host:port`` and hands every connection to the SDK's server on
    ``127.0.0.1:upstream_port`` as described above. Raises RuntimeError if the port is taken."""

    def __init__(self, host: str, port: int, upstream_port: int,
                 ssl_context: ssl.SSLContext | None = None) -> None:
        self.upstream_port, self.ssl_context = upstream_port, ssl_context
        try:
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            self._listener = socket.create_server((host, port), family=family, backlog=16)
        except OSError as exc:
            raise RuntimeError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._listener.settimeout(0.2)
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._open: set[socket.socket] = set()
        self._closing = False
        self.copied_bytes = 0
        self.copy_cpu_s = 0.0  # CPU time of the copying threads, once their connection ended
        self._acceptor = threading.Thread(target=self._accept, name="foxglove-gate",
                                          daemon=True)
        self._acceptor.start()

    def _accept(self) -> None:
        while not self._closing:
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(client,), name="foxglove-gate-conn",
                             daemon=True).start()

    def _track(self, sock: socket.socket) -> bool:
        with self._lock:
            if self._closing:
                return False
            self._open.add(sock)
            return True

    def _serve(self, client: socket.socket) -> None:
        upstream = None
        try:
            client.settimeout(HANDSHAKE_TIMEOUT_S)
            if self.ssl_context is not None:
                client = self.ssl_context.wrap_socket(client, server_side=True)
            if not self._track(client):
                return
            head, rest = _read_head(client)
            head, answer_as = rewrite_request(head)
            upstream = socket.create_connection(("127.0.0.1", self.upstream_port),
                                                timeout=HANDSHAKE_TIMEOUT_S)
            if not self._track(upstream):
                return
            upstream.sendall(head + rest)
            response, rest = _read_head(upstream)
            client.sendall(rewrite_response(response, answer_as) + rest)
            client.settimeout(None)
            upstream.settimeout(None)
            if isinstance(client, ssl.SSLSocket):
                self._copy_tls(client, upstream)
                return
            back = threading.Thread(target=self._copy, args=(upstream, client),
                                    name="foxglove-gate-out", daemon=True)
            back.start()
            self._copy(client, upstream)
            back.join()
        except (OSError, ConnectionError, ssl.SSLError) as exc:
            if not self._closing and not isinstance(exc, ConnectionResetError):
                print(f"foxglove bridge: a client's connection failed: {exc}", file=sys.stderr,
                      flush=True)
        finally:
            for sock in (client, upstream):
                if sock is not None:
                    with self._lock:
                        self._open.discard(sock)
                    sock.close()

    def _copy(self, source: socket.socket, target: socket.socket) -> None:
        """Bytes from source to target until source ends; then target is told no more comes."""
        started, copied = time.thread_time(), 0
        buffer = memoryview(bytearray(CHUNK))
        try:
            while True:
                n = source.recv_into(buffer)
                if not n:
                    break
                target.sendall(buffer[:n])
                copied += n
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                target.shutdown(socket.SHUT_WR)
            self._count(copied, started)

    def _copy_tls(self, client: ssl.SSLSocket, upstream: socket.socket) -> None:
        """Both ways in one thread: an SSL socket must not be read and written from two
        threads at once. What TLS already decrypted (``pending``) is read before waiting."""
        started, copied = time.thread_time(), 0
        buffer = memoryview(bytearray(CHUNK))
        try:
            while True:
                readable = [client] if client.pending() else select.select(
                    [client, upstream], [], [])[0]
                if upstream in readable:
                    n = upstream.recv_into(buffer)
                    if not n:
                        break
                    client.sendall(buffer[:n])
                    copied += n
                if client in readable:
                    data = client.recv(CHUNK)
                    if not data:
                        break
                    upstream.sendall(data)
        except (OSError, ValueError):  # a socket closed under us (close())
            pass
        finally:
            self._count(copied, started)

    def _count(self, copied: int, started: float) -> None:
        with self._lock:
            self.copied_bytes += copied
            self.copy_cpu_s += time.thread_time() - started

    def close(self) -> None:
        with self._lock:
            self._closing = True
            open_sockets = list(self._open)
        self._listener.close()
        self._acceptor.join()
        for sock in open_sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)


def tls_context(certfile: str, keyfile: str) -> ssl.SSLContext:
    """A server TLS context, or ValueError naming the file that could not be used."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        context.load_cert_chain(certfile, keyfile)
    except (OSError, ssl.SSLError) as exc:
        raise ValueError(f"TLS certificate {certfile} / key {keyfile}: {exc}") from None
    return context

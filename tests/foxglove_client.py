"""A minimal client of the Foxglove WebSocket protocol on the standard library (RFC 6455
framing; the protocol's serverInfo, advertise, subscribe and binary messageData), written from
the protocol's specification and independent of foxglove-sdk, which serves the live view."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import socket
import struct

SUBPROTOCOLS = "foxglove.sdk.v1, foxglove.websocket.v1"
MESSAGE_DATA = 0x01  # the first byte of a binary messageData


class FoxgloveClient:
    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 10.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           f"Sec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {SUBPROTOCOLS}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed during the handshake")
            head += chunk
        head, self.buffer = head.split(b"\r\n\r\n", 1)
        lines = head.decode("latin-1").split("\r\n")
        if " 101 " not in lines[0]:
            raise ConnectionError(f"no upgrade: {lines[0]}")
        headers = {k.strip().lower(): v.strip() for k, _, v in
                   (line.partition(":") for line in lines[1:])}
        self.subprotocol = headers.get("sec-websocket-protocol")
        self.channels: dict[int, dict] = {}  # channel id -> its advertisement
        self.server_info: dict | None = None
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self.messages: list[tuple[int, int, bytes]] = []  # (channel id, log time, payload)
        self.closed = False
        self.parts: list[bytes] = []  # a fragmented message so far
        self.opcode = 0

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        header = bytes([0x80 | opcode])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def _frame(self) -> tuple[bool, int, bytes] | None:
        """The first whole frame in the buffer (fin, opcode, payload), taken out; None if the
        buffer holds none yet."""
        buffer = self.buffer
        if len(buffer) < 2:
            return None
        b0, b1 = buffer[0], buffer[1]
        n, at = b1 & 0x7F, 2
        if n == 126:
            if len(buffer) < 4:
                return None
            n, at = struct.unpack_from(">H", buffer, 2)[0], 4
        elif n == 127:
            if len(buffer) < 10:
                return None
            n, at = struct.unpack_from(">Q", buffer, 2)[0], 10
        mask = None
        if b1 & 0x80:
            mask, at = buffer[at:at + 4], at + 4
        if len(buffer) < at + n:
            return None
        data, self.buffer = buffer[at:at + n], buffer[at + n:]
        if mask:
            data = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        return bool(b0 & 0x80), b0 & 0x0F, data

    def poll(self, timeout: float) -> bool:
        """Handle every whole message received within ``timeout`` s (pings answered); False
        if nothing came or the server closed the connection (``closed``)."""
        if self.closed:
            return False
        self.sock.settimeout(timeout)
        try:
            chunk = self.sock.recv(65536)
        except TimeoutError:
            chunk = None  # what is buffered is handled all the same (below)
        if chunk == b"":
            self.closed = True
            return False
        had = bool(self.buffer)  # e.g. frames that came with the handshake's reply
        self.buffer += chunk or b""
        if not chunk and not had:
            return False
        while (frame := self._frame()) is not None:
            fin, opcode, data = frame
            if opcode == 0x9:
                self._send(0xA, data)
            elif opcode == 0x8:
                self.closed = True
                return False
            elif opcode in (0x0, 0x1, 0x2):
                self.parts.append(data)
                self.opcode = opcode or self.opcode
                if fin:
                    self.handle(self.opcode, b"".join(self.parts))
                    self.parts = []
        return True

    def handle(self, opcode: int, data: bytes) -> None:
        if opcode == 0x1:
            message = json.loads(data)
            op = message.get("op")
            if op == "serverInfo":
                self.server_info = message
            elif op == "advertise":
                for channel in message["channels"]:
                    self.channels[channel["id"]] = channel
            elif op == "unadvertise":
                for channel_id in message["channelIds"]:
                    self.channels.pop(channel_id, None)
        elif opcode == 0x2 and data[0] == MESSAGE_DATA:
            subscription, log_time = struct.unpack_from("<IQ", data, 1)
            self.messages.append((self.subscriptions[subscription], log_time, data[13:]))

    def channel_of(self, topic: str) -> dict | None:
        return next((c for c in self.channels.values() if c["topic"] == topic), None)

    def subscribe(self, *topics: str) -> None:
        wanted = []
        for topic in topics:
            channel = self.channel_of(topic)
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = channel["id"]
            wanted.append({"id": sub_id, "channelId": channel["id"]})
        self._send(0x1, json.dumps({"op": "subscribe", "subscriptions": wanted}).encode())

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        """(log time, payload) of every message received on ``topic``."""
        channel_id = self.channel_of(topic)["id"]
        return [(t, payload) for c, t, payload in self.messages if c == channel_id]

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._send(0x8, struct.pack(">H", 1000))
        self.sock.close()


def try_connect(port: int, host: str = "127.0.0.1") -> FoxgloveClient | None:
    """A client if the server listens (for ``processes.wait_for``), else None."""
    try:
        return FoxgloveClient(port, host)
    except (ConnectionError, OSError):
        return None

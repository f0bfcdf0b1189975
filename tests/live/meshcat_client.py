"""Minimal WebSocket clients for the tests: one that talks to Drake's Meshcat as its page does,
one that drives Chromium through its DevTools protocol. Standard library sockets, plus msgpack
(a dependency of dask's distributed) for Meshcat's messages.

The page sends each control event as one binary frame holding a msgpack map, e.g.
``{"type": "button", "name": NAME}`` or ``{"type": "gamepad", "name": "", "gamepad": {...}}``.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import time
import urllib.parse

import msgpack


class WebSocket:
    """A client WebSocket (RFC 6455): masked frames out, unmasked frames in."""

    def __init__(self, url: str, timeout_s: float = 10.0):
        parts = urllib.parse.urlparse(url)
        host, port = parts.hostname, parts.port or 80
        path = parts.path or "/"
        self._sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        )
        self._sock.sendall(request.encode())
        response = b""
        deadline = time.monotonic() + timeout_s
        while b"\r\n\r\n" not in response and time.monotonic() < deadline:
            response += self._sock.recv(4096)
        head, _, self._pending = response.partition(b"\r\n\r\n")
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"no WebSocket upgrade from {url}: {response[:80]!r}")

    def _send(self, opcode: int, payload: bytes) -> None:
        header = bytearray([0x80 | opcode])
        n = len(payload)
        if n < 126:
            header.append(0x80 | n)
        elif n < 1 << 16:
            header.append(0x80 | 126)
            header += n.to_bytes(2, "big")
        else:
            header.append(0x80 | 127)
            header += n.to_bytes(8, "big")
        mask = os.urandom(4)
        header += mask
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self._sock.sendall(bytes(header) + masked)

    def send_binary(self, payload: bytes) -> None:
        self._send(0x2, payload)

    def send_text(self, text: str) -> None:
        self._send(0x1, text.encode())

    def _read(self, n: int) -> bytes:
        while len(self._pending) < n:
            chunk = self._sock.recv(65536)
            if not chunk:
                raise ConnectionError("WebSocket closed")
            self._pending += chunk
        data, self._pending = self._pending[:n], self._pending[n:]
        return data

    def recv(self) -> tuple[int, bytes]:
        """The next complete message: ``(opcode, payload)`` (control frames skipped)."""
        message = b""
        while True:
            b0, b1 = self._read(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = int.from_bytes(self._read(2), "big")
            elif n == 127:
                n = int.from_bytes(self._read(8), "big")
            payload = self._read(n)
            if opcode >= 0x8:  # close, ping, pong
                continue
            message += payload
            if b0 & 0x80:
                return opcode, message

    def close(self) -> None:
        self._sock.close()


class MeshcatPageClient(WebSocket):
    """Connects to Meshcat on ``port`` like a browser tab; sends the page's events."""

    def __init__(self, port: int, host: str = "localhost", timeout_s: float = 5.0):
        super().__init__(f"ws://{host}:{port}/", timeout_s)

    def send(self, message: dict) -> None:
        self.send_binary(msgpack.packb(message))

    def click(self, button: str) -> None:
        self.send({"type": "button", "name": button})

    def gamepad(self, axes, button_values, index: int = 0) -> None:
        self.send(
            {
                "type": "gamepad",
                "name": "",
                "gamepad": {
                    "index": index,
                    "button_values": [float(v) for v in button_values],
                    "axes": [float(v) for v in axes],
                },
            }
        )


class DevTools(WebSocket):
    """Chromium's DevTools protocol on one page target: :meth:`call` a method, get its result."""

    def __init__(self, url: str, timeout_s: float = 30.0):
        super().__init__(url, timeout_s)
        self._id = 0

    def call(self, method: str, **params) -> dict:
        self._id += 1
        self.send_text(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            _, payload = self.recv()
            message = json.loads(payload)
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})

    def press(self, code: str, key: str, key_code: int) -> None:
        """A real key press (down, up) as the page's keyboard sees it."""
        for kind in ("keyDown", "keyUp"):
            self.call(
                "Input.dispatchKeyEvent",
                type=kind,
                code=code,
                key=key,
                windowsVirtualKeyCode=key_code,
                nativeVirtualKeyCode=key_code,
            )

"""A minimal WebSocket client that talks to Drake's Meshcat as its page does (tests only).

The page sends each control event as one binary frame holding a msgpack map, e.g.
``{"type": "button", "name": NAME}`` or ``{"type": "gamepad", "name": "", "gamepad": {...}}``.
Standard library sockets plus msgpack (a dependency of dask's distributed).
"""

from __future__ import annotations

import base64
import os
import socket
import time

import msgpack


class MeshcatPageClient:
    """Connects to ``ws://host:port/`` like a browser tab; :meth:`send` one event."""

    def __init__(self, port: int, host: str = "localhost", timeout_s: float = 5.0):
        self._sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        )
        self._sock.sendall(request.encode())
        response = b""
        deadline = time.monotonic() + timeout_s
        while b"\r\n\r\n" not in response and time.monotonic() < deadline:
            response += self._sock.recv(4096)
        if b" 101 " not in response.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"no WebSocket upgrade from Meshcat: {response[:80]!r}")

    def send(self, message: dict) -> None:
        payload = msgpack.packb(message)
        header = bytearray([0x82])  # FIN + binary frame
        n = len(payload)
        if n < 126:
            header.append(0x80 | n)
        else:
            header.append(0x80 | 126)
            header += n.to_bytes(2, "big")
        mask = os.urandom(4)
        header += mask
        self._sock.sendall(bytes(header) + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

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

    def close(self) -> None:
        self._sock.close()

"""A TCP relay on loopback that counts the bytes it carries each way.

``navpatch bench grounding-fanout``'s ``edge-tcp`` mode puts it on the link between two routers
(the robot's and the edge machine's, as ``deploy/docker-compose.yml`` links them), so that the
bytes crossing that link, the robot's Wi-Fi in a deployment, are counted, not inferred.
"""

from __future__ import annotations

import contextlib
import socket
import threading


class CountingRelay:
    """Accepts on ``127.0.0.1:port`` and relays each connection to ``127.0.0.1:target_port``;
    ``to_target`` and ``from_target`` are the bytes carried towards and back from the target."""

    def __init__(self, target_port: int):
        self.target_port = target_port
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.to_target = self.from_target = 0
        self._lock = threading.Lock()
        self._socks: list[socket.socket] = []
        threading.Thread(target=self._accept, name="relay-accept", daemon=True).start()

    def counts(self) -> tuple[int, int]:
        """(bytes towards the target, bytes back from it) so far."""
        with self._lock:
            return self.to_target, self.from_target

    def close(self) -> None:
        """Stop accepting and cut every relayed connection."""
        with contextlib.suppress(OSError):
            self.server.close()
        for s in self._socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.server.accept()
                target = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:  # closed
                return
            self._socks += [conn, target]
            for src, dst, towards in ((conn, target, True), (target, conn, False)):
                args = (src, dst, towards)
                threading.Thread(target=self._pipe, args=args, daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket, towards: bool) -> None:
        try:
            while data := src.recv(1 << 16):
                with self._lock:  # counted first: once the far end has the bytes, so do counts
                    if towards:
                        self.to_target += len(data)
                    else:
                        self.from_target += len(data)
                dst.sendall(data)
        except OSError:
            pass
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)

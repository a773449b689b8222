"""The camera emulator served as a camera on a local socket, for the real-rig code path.

`orient emulate` runs the emulated world in wall time; this server lets a camera backend
(`rig.camera.SocketCamera`, spec `socket:PATH`) grab its frames the way it grabs a real
camera's: each grab waits for the next frame time (`fps`), the world is advanced to it,
and the frame is rendered. No truth crosses the socket: a real camera has none.

Wire format (one connection per client, any number of grabs): the client writes `G`;
the server answers a 20-byte header `struct "<4sIId"` = (b"OFR1", height_px, width_px,
t_s) and then height × width bytes of 8-bit mono image, row-major.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import struct
import threading
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

MAGIC = b"OFR1"
HEADER = struct.Struct("<4sIId")
GRAB = b"G"


class FrameServer:
    """Serves `camera` (a `CameraEmulator`) on a Unix socket at `path`, under `world_lock`."""

    def __init__(self, camera: Any, clock: Any, path: str | os.PathLike[str], world_lock: threading.Lock) -> None:
        self.camera = camera
        self.clock = clock
        self.path = str(path)
        self.world_lock = world_lock
        self.frames_served = 0
        self.errors: list[str] = []
        if Path(self.path).exists() or Path(self.path).is_symlink():
            Path(self.path).unlink()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(self.path)
        self._sock.listen(4)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="frame-server", daemon=True)
        self._thread.start()

    def grab(self) -> tuple[bytes, int, int, float]:
        """The next frame (waits for its time on the clock): image bytes, height, width, t_s."""
        cam = self.camera
        now = self.clock.now()
        index = max(cam.frame_index + 1, int(math.ceil(now * cam.fps - 1e-9)))
        t_s = index / cam.fps
        if t_s > now:
            self.clock.sleep(t_s - now)
        with self.world_lock:
            cam.world.advance_to(max(t_s, cam.world.t_s))
            cam.frame_index = index
            image, t, _truth = cam.render_now()
        self.frames_served += 1
        return image.tobytes(), image.shape[0], image.shape[1], float(t)

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), name="frame-client", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        with conn:
            while not self._closed.is_set():
                try:
                    request = conn.recv(1)
                except OSError:
                    return
                if not request:
                    return
                if request != GRAB:
                    continue  # anything else is ignored, as a line of noise would be
                try:
                    data, h, w, t_s = self.grab()
                    conn.sendall(HEADER.pack(MAGIC, h, w, t_s) + data)
                except OSError:
                    return
                except Exception as exc:  # the server keeps serving; the client sees the socket close
                    log.exception("frame server: grab failed")
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    return

    def close(self) -> None:
        self._closed.set()
        try:
            self._sock.close()
        finally:
            try:
                Path(self.path).unlink()
            except OSError:
                pass

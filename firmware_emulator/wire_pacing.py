"""Reply bytes released at a serial line's pace, on the wall clock.

A real controller at 9600 baud sends a 60-byte `?` block over ~62 ms, one byte every
10 bit times (8N1: start, 8 data, stop); a pty hands it over at once. A client that reads
one line per read, or times its reads, sees a real line only when the emulator keeps the
pace: `WirePacer` queues what the firmware sends and writes each byte when a UART would
have finished sending it. For emulators serving outside programs in wall time
(`orient emulate`); never on the simulated clock, where time is not the wall's.
"""

from __future__ import annotations

import threading
import time
from typing import Callable


class WirePacer:
    """Writes queued bytes through `write` at `baud` (`bits_per_byte` bit times each), on a thread."""

    def __init__(self, write: Callable[[bytes], object], baud: int, *, bits_per_byte: int = 10,
                 name: str = "pacer") -> None:
        if baud <= 0 or bits_per_byte <= 0:
            raise ValueError(f"{name}: baud and bits_per_byte must be positive, got {baud}, {bits_per_byte}")
        self.baud = baud
        self.byte_s = bits_per_byte / baud
        self._write = write
        self._queue = bytearray()
        self._cond = threading.Condition()
        self._closed = False
        self._line_free_s = 0.0  # when the last byte handed to the line has gone out
        self._thread = threading.Thread(target=self._run, name=f"{name}-pacer", daemon=True)
        self._thread.start()

    def put(self, data: bytes) -> None:
        """Queue bytes to be sent at the line's pace (returns at once)."""
        with self._cond:
            now = time.monotonic()
            if not self._queue and self._line_free_s < now:  # an idle line: the first byte starts now
                self._line_free_s = now
            self._queue += data
            self._cond.notify_all()

    def pending(self) -> int:
        with self._cond:
            return len(self._queue)

    def _due(self) -> tuple[bytes, float]:
        """Under the lock: the bytes a UART has finished by now, and how long to wait otherwise."""
        now = time.monotonic()
        n = int((now - self._line_free_s) / self.byte_s + 1e-9)
        if n == 0:
            return b"", self._line_free_s + self.byte_s - now
        chunk = bytes(self._queue[:n])
        del self._queue[:n]
        self._line_free_s += len(chunk) * self.byte_s
        return chunk, 0.0

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                chunk, wait_s = self._due()
            if chunk:
                self._write(chunk)
            elif wait_s > 0:
                time.sleep(wait_s)

    def close(self) -> None:
        """Stop; bytes not yet sent are dropped (the line went down)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)

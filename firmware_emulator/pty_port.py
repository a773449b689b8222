"""A device's serial port, emulated: a raw pseudo-terminal served by a firmware object.

Any serial program can open `PtyPort.path` (or its stable symlink) as it would open
`/dev/ttyUSB0`. The `DeviceServer` reads what the client writes, hands it to the
firmware, and writes the firmware's replies back, through the port's fault hooks.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import random
import select
import struct
import termios
import threading
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .clock import Scheduler

log = logging.getLogger(__name__)


_TERMIOS_BAUDS = {getattr(termios, f"B{rate}"): rate for rate in
                  (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400) if hasattr(termios, f"B{rate}")}


def garble_at_wrong_speed(data: bytes) -> bytes:
    """What a UART reads of bytes sent at another speed [INFERRED]: framing errors and bytes
    with the high bit set, never a printable character or a terminator, so nothing garbled
    can ever read as a command (or a reply) on the other side."""
    return bytes(0x80 | ((b * 37 + 11) & 0x7F) for b in data)


class PtyPort:
    """A raw-mode pty pair; the emulator keeps the master (and a slave fd, so that
    clients may close and reopen the port without the master seeing a hang-up)."""

    def __init__(self, name: str, link_dir: str | os.PathLike[str] | None = None) -> None:
        self.name = name
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        attrs = termios.tcgetattr(self._slave_fd)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave_fd, termios.TCSANOW, attrs)
        flags = fcntl.fcntl(self.master_fd, fcntl.F_GETFL)
        fcntl.fcntl(self.master_fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self.path = os.ttyname(self._slave_fd)
        self.link: str | None = None
        if link_dir is not None:
            Path(link_dir).mkdir(parents=True, exist_ok=True)
            link = Path(link_dir) / name
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(self.path)
            self.link = str(link)
        self.closed = False
        self.overrun_bytes = 0

    def client_baud(self) -> int | None:
        """The speed the client set on its side of the pty (termios), in baud; None if not a
        standard rate. A pty moves bytes at any speed; this is what the client asked for."""
        if self.closed:
            return None
        try:
            ospeed = termios.tcgetattr(self._slave_fd)[5]
        except termios.error:
            return None
        return _TERMIOS_BAUDS.get(ospeed)

    @property
    def client_path(self) -> str:
        """The name a client should open: the stable symlink if there is one."""
        return self.link or self.path

    def pending(self) -> int:
        """Bytes written by the client and not yet read by the emulator."""
        if self.closed:
            return 0
        buf = fcntl.ioctl(self.master_fd, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def read(self, max_bytes: int = 4096) -> bytes:
        try:
            return os.read(self.master_fd, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Write to the client; bytes that do not fit the pty buffer are lost, as on an
        overrun UART. Returns how many bytes went out."""
        if self.closed:
            return 0
        view = memoryview(data)
        sent = 0
        while view:
            try:
                n = os.write(self.master_fd, view)
            except BlockingIOError:
                self.overrun_bytes += len(view)
                break
            except OSError:
                break
            sent += n
            view = view[n:]
        return sent

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for fd in (self.master_fd, self._slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link:
            try:
                os.unlink(self.link)
            except OSError:
                pass


@dataclass
class FaultPlan:
    """Faults a port can suffer; all off by default. Draws come from the port's own seeded RNG.

    - latency_s: every reply is delayed by this much clock time.
    - drop_prob / corrupt_prob: each reply write is dropped / has one byte flipped.
    - error_replies: the next N commands get the device's own error reply.
    - stall_moves: moves start but never finish.
    - disconnect_at_s: the port vanishes at this clock time.
    - silent_at_s: from this clock time on the device answers nothing, the port stays (a
      controller powered off, or its cable pulled, behind a USB adapter that stays plugged in).
    - alarm_at_s / alarm / alarm_repeats (a pump's): at this clock time the device raises its
      alarm `alarm` (the New Era letter: S stalled, R reset, T safe-mode timeout, E, O), stops
      any run, and answers the next `alarm_repeats` requests with it (1: an alarm that clears
      once acknowledged; more: one that keeps coming back, as a jammed syringe does).
    """

    latency_s: float = 0.0
    drop_prob: float = 0.0
    corrupt_prob: float = 0.0
    error_replies: int = 0
    stall_moves: bool = False
    disconnect_at_s: float | None = None
    silent_at_s: float | None = None
    alarm_at_s: float | None = None
    alarm: str = "S"
    alarm_repeats: int = 1
    seed: int = 0
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("drop_prob", "corrupt_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"fault {name} must be within 0..1, got {value}")
        if self.latency_s < 0:
            raise ValueError(f"fault latency_s must be >= 0, got {self.latency_s}")
        if self.alarm not in ("S", "R", "T", "E", "O"):
            raise ValueError(f"fault alarm must be one of S, R, T, E, O, got {self.alarm!r}")
        if self.alarm_repeats < 1:
            raise ValueError(f"fault alarm_repeats must be >= 1, got {self.alarm_repeats}")
        self.rng = random.Random(self.seed)

    def take_error(self) -> bool:
        """True (and counted) when this command should get an error reply."""
        if self.error_replies > 0:
            self.error_replies -= 1
            return True
        return False

    @classmethod
    def from_dict(cls, values: dict) -> "FaultPlan":
        known = {k: v for k, v in values.items() if k in cls.__dataclass_fields__ and k != "rng"}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"unknown fault setting(s): {', '.join(unknown)}")
        return cls(**known)


class Firmware:
    """Base of an emulated controller: receives raw bytes, replies through `send`.

    Subclasses implement `receive(data)`. State changes must happen under `self.lock`
    (the server holds it while `receive` runs; `schedule` wraps events in it).
    """

    def __init__(self, clock: Scheduler) -> None:
        self.clock = clock
        self.faults = FaultPlan()
        self.lock = threading.RLock()
        self._send: Callable[[bytes], None] = lambda data: None

    def attach(self, send: Callable[[bytes], None]) -> None:
        self._send = send

    def send(self, data: bytes) -> None:
        """Reply to the client, through the port's faults."""
        faults = self.faults
        if faults.latency_s > 0:
            self.schedule(faults.latency_s, lambda: self._send_now(data))
        else:
            self._send_now(data)

    def _send_now(self, data: bytes) -> None:
        faults = self.faults
        if faults.silent_at_s is not None and self.clock.now() >= faults.silent_at_s:
            return
        if faults.drop_prob and faults.rng.random() < faults.drop_prob:
            return
        if faults.corrupt_prob and data and faults.rng.random() < faults.corrupt_prob:
            i = faults.rng.randrange(len(data))
            data = data[:i] + bytes([data[i] ^ (1 << faults.rng.randrange(8))]) + data[i + 1 :]
        self._send(data)

    def schedule(self, dt_s: float, fn: Callable[[], None]):
        """Run `fn` after `dt_s` of clock time, under the firmware's lock."""

        def locked() -> None:
            with self.lock:
                fn()

        return self.clock.call_later(dt_s, locked)

    def receive(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class LineFirmware(Firmware):
    """Firmware whose commands end in CR (LF accepted and ignored where it follows CR)."""

    max_line = 256

    def __init__(self, clock: Scheduler) -> None:
        super().__init__(clock)
        self._buffer = bytearray()

    def receive(self, data: bytes) -> None:
        for byte in data:
            if byte in (0x0D, 0x0A):
                if byte == 0x0A and not self._buffer and self._last_was_cr:
                    self._last_was_cr = False
                    continue
                self._last_was_cr = byte == 0x0D
                line = bytes(self._buffer)
                self._buffer.clear()
                self.handle_line(line)
            else:
                self._last_was_cr = False
                if len(self._buffer) < self.max_line:
                    self._buffer.append(byte)

    _last_was_cr = False

    def handle_line(self, line: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class DeviceServer:
    """Serves one firmware on one pty, on its own thread, until `close()` (or, after
    `serve_on_demand()`, on the thread that calls `serve_until`: a simulated run).

    Counts the bytes it has handled (`bytes_received`, counted once `receive` returned)
    and written (`bytes_sent`), so that whoever wires a simulated run together can
    settle the port exactly before time moves: a pty's master does not see the
    client's bytes at once (the kernel hands them over asynchronously), so "nothing
    pending" is not proof of "nothing in flight"; a byte count is.
    """

    def __init__(self, name: str, firmware: Firmware, link_dir: str | os.PathLike[str] | None = None, *,
                 pace_baud: int | None = None, check_baud: bool = False) -> None:
        self.name = name
        self.firmware = firmware
        self.port = PtyPort(name, link_dir)
        # [INFERRED] switch: when the client's termios speed differs from the device's own
        # (`firmware.baud`), both directions are garbled, as on a real line at the wrong baud.
        self.check_baud = check_baud
        # With `pace_baud`, replies leave at that line's pace on the wall clock (wire_pacing.py):
        # for outside programs in wall time, never on the simulated clock.
        self.pacer = None
        if pace_baud is not None:
            from .wire_pacing import WirePacer

            self.pacer = WirePacer(self._write_now, pace_baud, name=name)
        self.bytes_received = 0
        self.bytes_sent = 0
        self.firmware.attach(self._write)
        self.errors: list[str] = []
        self._progress = threading.Condition(self.firmware.lock)
        self._stop = threading.Event()
        self.on_demand = False
        self._thread = threading.Thread(target=self._serve, name=f"emulator-{name}", daemon=True)
        self._schedule_faults(firmware.faults)
        self._thread.start()

    @property
    def path(self) -> str:
        return self.port.client_path

    def set_faults(self, faults: FaultPlan) -> None:
        with self.firmware.lock:
            self.firmware.faults = faults
        self._schedule_faults(faults)

    def _schedule_faults(self, faults: FaultPlan) -> None:
        """The plan's timed faults on the firmware's clock: the disconnect, the alarm."""
        if faults.disconnect_at_s is not None:
            self.firmware.clock.call_at(faults.disconnect_at_s, self.disconnect)
        raise_alarm = getattr(self.firmware, "raise_alarm", None)
        if faults.alarm_at_s is not None:
            if raise_alarm is None:
                raise ValueError(f"{self.name}: this device has no alarms (alarm_at_s is a pump's fault)")
            kind, repeats = faults.alarm, faults.alarm_repeats

            def fire() -> None:
                with self.firmware.lock:
                    raise_alarm(kind, repeats)

            self.firmware.clock.call_at(faults.alarm_at_s, fire)

    def wait_received(self, n_bytes: int, max_wall_s: float = 5.0) -> bool:
        """Block until the firmware has handled the first `n_bytes` the client wrote.

        False if the port is gone or the wall-time bound passed (never a hang).
        """
        deadline = _monotonic() + max_wall_s
        with self._progress:
            while self.bytes_received < n_bytes:
                remaining = self._time_left_s(n_bytes, deadline, max_wall_s)
                if remaining is None:
                    return False
                self._progress.wait(min(remaining, 0.05))
        return True

    def _time_left_s(self, n_bytes: int, deadline: float, max_wall_s: float) -> float | None:
        """Wall time left to wait for the first `n_bytes` to be handled; None when the port is gone
        or the bound passed (said in the log)."""
        if self.port.closed or self._stop.is_set():
            return None
        remaining = deadline - _monotonic()
        if remaining <= 0:
            log.warning("%s: emulator handled %d of %d bytes within %.1f s",
                        self.name, self.bytes_received, n_bytes, max_wall_s)
            return None
        return remaining

    def serve_on_demand(self) -> None:
        """Stop the serving thread: from now on `serve_until` handles the client's bytes on
        the caller's thread (a simulated run, where the one thread that moves the clock
        also does the emulators' work: no thread hand-over per request)."""
        with self._progress:
            self.on_demand = True
            self._progress.notify_all()

    def serve_until(self, n_bytes: int, max_wall_s: float = 5.0) -> bool:
        """On demand: read and handle the client's bytes until the first `n_bytes` are handled.

        Waits in select() for the kernel to hand them over (a pty delivers asynchronously);
        False if the port is gone or the wall-time bound passed (never a hang).
        """
        if not self.on_demand:
            return self.wait_received(n_bytes, max_wall_s)
        deadline = _monotonic() + max_wall_s
        fd = self.port.master_fd
        while self.bytes_received < n_bytes:
            remaining = self._time_left_s(n_bytes, deadline, max_wall_s)
            if remaining is None:
                return False
            try:
                ready, _, _ = select.select([fd], [], [], remaining)
            except (OSError, ValueError):
                return False
            if ready:
                self._handle_available()
        return True

    def _handle_available(self) -> None:
        """Hand whatever the client wrote to the firmware (under its lock)."""
        with self._progress:
            if self.port.closed:
                return
            data = self.port.read()
            if not data:
                return
            if self.speed_mismatch():
                data = garble_at_wrong_speed(data)
            try:
                self.firmware.receive(data)
            except Exception as exc:  # the emulator keeps serving whatever it is sent
                log.exception("%s: firmware raised on %r", self.name, data)
                self.errors.append(f"{type(exc).__name__}: {exc}")
            finally:
                self.bytes_received += len(data)
                self._progress.notify_all()

    def disconnect(self) -> None:
        """The port vanishes, as when a USB adapter is pulled."""
        self._stop.set()
        with self._progress:
            self._progress.notify_all()
        self.port.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        if self.pacer is not None:
            self.pacer.close()
        self.port.close()

    def speed_mismatch(self) -> bool:
        """True when the baud check is on and the client's speed is not the device's."""
        if not self.check_baud:
            return False
        device_baud = getattr(self.firmware, "baud", None)
        client_baud = self.port.client_baud()
        return device_baud is not None and client_baud is not None and client_baud != device_baud

    def _write(self, data: bytes) -> None:
        if self.pacer is not None:
            self.pacer.put(data)
            return
        self._write_now(data)

    def _write_now(self, data: bytes) -> None:
        with self.firmware.lock:
            if self.port.closed:
                return
            if self.speed_mismatch():
                data = garble_at_wrong_speed(data)
            self.bytes_sent += self.port.write(data)

    def _serve(self) -> None:
        while not self._stop.is_set() and not self.on_demand:
            try:
                ready, _, _ = select.select([self.port.master_fd], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            with self._progress:
                if self.port.closed or self.on_demand:  # on demand: the caller reads
                    return
            self._handle_available()


def _monotonic() -> float:
    import time

    return time.monotonic()

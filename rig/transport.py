"""One device's serial port as the drivers see it: pyserial underneath, one lock, clock-timed reads.

Every read has a timeout measured on the rig's clock, so a driver never hangs and never
calls `time.sleep`: on the wall clock the transport blocks in pyserial; on the emulated
bench (where the wiring module installs `emulated_sync`) it looks at what has arrived,
then lets simulated time pass in small poll steps until the reply is due.

Taps see every byte each way (one call per write and per line/frame read), for the
recorder. `last_exchange` keeps the last request and reply for error messages.
"""

from __future__ import annotations

import errno
import logging
import threading
from dataclasses import dataclass
from typing import Any, Callable

import serial

from .clock import Clock
from .errors import DeviceTimeout, PortLost, ProtocolError

try:  # pyserial's flush() on a vanished POSIX port raises termios.error, not OSError
    from termios import error as _TermiosError
except ImportError:  # pragma: no cover - Windows
    _TermiosError = OSError

Tap = Callable[[str, str, bytes, float], None]
"""tap(port_name, direction 'tx' | 'rx' | 'discard', data, clock time)"""

retry_log = logging.getLogger("rig.retry")
"""Every retry is one WARNING record here, with `port`, `request`, `attempt`, `reason` and `t_s`
as record attributes (`extra`): a recorder or a log handler sees each one."""


@dataclass(frozen=True)
class RetryPolicy:
    """How an idempotent request is retried after a timeout or a garbled reply.

    `attempts` in all (the first included); before attempt k+1 the driver waits
    `backoff_s * factor**(k-1)` (at most `max_backoff_s`) on the rig's clock, then drains
    whatever arrived meanwhile, so a late or broken reply is not taken for the next one.

    An attempt fails when its echo or its reply is lost or garbled: at the worst recoverable line
    (3 % of writes dropped, 2 % garbled) ~10 % of attempts, ~5 % on the campaign's average line. A
    1,000-run campaign sends ~10⁶ queries: with 4 attempts ~6 of them fail for good at 5 % (two ended
    runs at ff70b43, campaign 0 8 and 34 7), with 6 ~0.02. A device that is gone is declared lost
    after `attempts` timeouts.
    """

    attempts: int = 6
    backoff_s: float = 0.01
    factor: float = 2.0
    max_backoff_s: float = 0.2

    def __post_init__(self) -> None:
        if self.attempts < 1 or not (self.backoff_s >= 0 and self.factor >= 1 and self.max_backoff_s >= 0):
            raise ValueError(f"RetryPolicy needs attempts >= 1, backoff_s >= 0, factor >= 1: {self}")

    def delay_s(self, failed_attempts: int) -> float:
        """The pause after `failed_attempts` (>= 1) failures."""
        return min(self.max_backoff_s, self.backoff_s * self.factor ** max(0, failed_attempts - 1))


NO_RETRY = RetryPolicy(attempts=1)


def note_retry(transport: Any, policy: RetryPolicy, failed_attempts: int, request: bytes,
               reason: BaseException | str, *, drain: bool = True) -> None:
    """Count and log one retry of `request`, back off on the transport's clock, drain the line.

    `transport.retries` counts the retries on that port (a `SerialTransport` or anything that
    stands in for one); the record goes to the `rig.retry` logger. `drain=False` leaves the
    draining to the driver (the stage accounts for owed `R`s in what it drains)."""
    transport.retries = getattr(transport, "retries", 0) + 1
    t_s = transport.clock.now()
    retry_log.warning("%s: retry %d of %r after %s", transport.name, failed_attempts, request, reason,
                      extra={"port": transport.name, "request": bytes(request), "attempt": failed_attempts,
                             "reason": str(reason), "t_s": t_s})
    pause = policy.delay_s(failed_attempts)
    if pause > 0:
        transport.clock.sleep(pause)
    if drain:
        transport.discard_input()


def _again_if_interrupted(call: Callable[[], object], attempts: int = 10) -> None:
    """`call()`, again when a signal's handler interrupted it (EINTR): termios' tcdrain is not retried by
    Python itself (PEP 475 covers os and select, not termios), and a Ctrl-C's handler is not a lost port."""
    for _ in range(attempts - 1):
        try:
            call()
            return
        except (OSError, _TermiosError) as exc:
            code = exc.errno if isinstance(exc, OSError) else (exc.args[0] if exc.args else None)
            if code != errno.EINTR:
                raise
    call()


class SerialTransport:
    """A serial port (device path or pyserial URL) with clock-timed, never-hanging reads."""

    def __init__(
        self,
        url: str,
        *,
        name: str,
        baudrate: int,
        clock: Clock,
        timeout_s: float = 1.0,
        poll_s: float = 0.001,
        max_buffer: int = 65536,
        **serial_kwargs: object,
    ) -> None:
        if baudrate <= 0:
            raise ValueError(f"{name}: baud rate must be positive, got {baudrate}")
        if timeout_s <= 0 or poll_s <= 0:
            raise ValueError(f"{name}: timeout_s and poll_s must be positive")
        self.name = name
        self.url = url
        self.baudrate = baudrate
        self.clock = clock
        self.timeout_s = timeout_s
        self.poll_s = poll_s
        self.max_buffer = max_buffer
        self.lock = threading.RLock()
        self.taps: list[Tap] = []
        # Installed by the wiring module on an emulated bench: `emulated_sync` makes what
        # has arrived exact; `emulated_wait(deadline)` lets simulated time pass towards it.
        self.emulated_sync: Callable[["SerialTransport"], None] | None = None
        self.emulated_wait: Callable[[float], None] | None = None
        self.bytes_written = 0
        self.bytes_pulled = 0
        self.retries = 0  # requests resent on this port (see `note_retry`)
        self._buffer = bytearray()
        self._last_request = b""
        self._last_reply = b""
        try:
            self._serial = serial.serial_for_url(
                url, baudrate=baudrate, timeout=0, write_timeout=timeout_s, **serial_kwargs
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortLost(f"cannot open serial port {url!r}: {exc}", port=name) from exc

    # -- what went on ------------------------------------------------------

    @property
    def last_exchange(self) -> str:
        if not self._last_request and not self._last_reply:
            return "none yet"
        return f"sent {self._last_request!r}, got {self._last_reply!r}"

    def _tap(self, direction: str, data: bytes) -> None:
        for tap in self.taps:
            tap(self.name, direction, data, self.clock.now())

    # -- writing -----------------------------------------------------------

    def write(self, data: bytes) -> None:
        """Send bytes; they leave at once (pyserial blocks at most `timeout_s` of wall time)."""
        try:
            n = self._serial.write(data)
            _again_if_interrupted(self._serial.flush)
        except (serial.SerialException, OSError, _TermiosError) as exc:  # flush() → tcdrain: termios.error
            raise PortLost(f"port vanished while writing: {exc}", port=self.name,
                           last_exchange=self.last_exchange) from exc
        if n is not None and n != len(data):
            raise PortLost(f"only {n} of {len(data)} bytes could be written", port=self.name,
                           last_exchange=self.last_exchange)
        self.bytes_written += len(data)
        self._last_request = bytes(data)
        self._last_reply = b""
        self._tap("tx", bytes(data))

    # -- reading -----------------------------------------------------------

    def _pull(self, block_s: float = 0.0) -> None:
        """Move whatever the port holds into the buffer; block up to `block_s` of wall time for the first byte."""
        try:
            if self.emulated_sync is not None:
                self.emulated_sync(self)
                block_s = 0.0
            waiting = self._serial.in_waiting
            if not waiting:
                # Even with nothing waiting, read: a port that has hung up reports itself
                # readable with no data, which pyserial raises (a vanished port, not a timeout).
                if block_s > 0:
                    self._serial.timeout = block_s
                    try:
                        first = self._serial.read(1)
                    finally:
                        self._serial.timeout = 0
                else:  # the port's timeout is 0 already: setting it would reconfigure the tty
                    first = self._serial.read(1)
                if not first:
                    return
                self._buffer += first
                self.bytes_pulled += len(first)
                waiting = self._serial.in_waiting
            if waiting:
                chunk = self._serial.read(waiting)
                self._buffer += chunk
                self.bytes_pulled += len(chunk)
        except (serial.SerialException, OSError, TypeError) as exc:
            # pyserial raises TypeError from a closed fd in some versions
            raise PortLost(f"port vanished while reading: {exc}", port=self.name,
                           last_exchange=self.last_exchange) from exc
        if len(self._buffer) > self.max_buffer:
            junk = bytes(self._buffer)
            self._buffer.clear()
            raise ProtocolError(f"{len(junk)} bytes arrived without a frame end", port=self.name,
                                last_exchange=self.last_exchange)

    def _wait(self, deadline_s: float) -> None:
        """Let time pass towards the deadline, the clock's way (raises nothing)."""
        remaining = deadline_s - self.clock.now()
        if remaining <= 0:
            return
        if self.emulated_wait is not None:
            self.emulated_wait(deadline_s)
        elif self.emulated_sync is not None:
            self.clock.sleep(min(self.poll_s, remaining))
        else:
            before = self.clock.now()
            self._pull(block_s=min(remaining, 0.05))
            if self.clock.now() == before:  # a clock that does not follow the wall (tests)
                self.clock.sleep(min(self.poll_s, remaining))

    def _take(self, n: int) -> bytes:
        out = bytes(self._buffer[:n])
        del self._buffer[:n]
        self._last_reply = out
        self._tap("rx", out)
        return out

    def _timeout(self, what: str, timeout_s: float) -> DeviceTimeout:
        partial = bytes(self._buffer)
        exc = DeviceTimeout(f"no {what} within {timeout_s:g} s (got {partial!r})", port=self.name,
                            last_exchange=self.last_exchange)
        exc.partial = partial  # type: ignore[attr-defined]
        return exc

    def read_until(self, terminator: bytes, timeout_s: float | None = None) -> bytes:
        """The bytes up to and including `terminator`, waiting at most `timeout_s` of clock time."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = self.clock.now() + timeout
        while True:
            index = self._buffer.find(terminator)
            if index >= 0:
                return self._take(index + len(terminator))
            self._pull()
            index = self._buffer.find(terminator)
            if index >= 0:
                return self._take(index + len(terminator))
            if self.clock.now() >= deadline:
                raise self._timeout(f"reply ending in {terminator!r}", timeout)
            self._wait(deadline)

    def read_exact(self, n_bytes: int, timeout_s: float | None = None) -> bytes:
        """Exactly `n_bytes`, waiting at most `timeout_s` of clock time."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = self.clock.now() + timeout
        while True:
            if len(self._buffer) >= n_bytes:
                return self._take(n_bytes)
            self._pull()
            if len(self._buffer) >= n_bytes:
                return self._take(n_bytes)
            if self.clock.now() >= deadline:
                raise self._timeout(f"{n_bytes} bytes", timeout)
            self._wait(deadline)

    def read_available(self) -> bytes:
        """Whatever has arrived by now, without waiting."""
        self._pull()
        if not self._buffer:
            return b""
        return self._take(len(self._buffer))

    def discard_input(self) -> bytes:
        """Drop stale or garbage bytes before a request (resynchronisation); returns them."""
        self._pull()
        junk = bytes(self._buffer)
        self._buffer.clear()
        if junk:
            self._tap("discard", junk)
        return junk

    def close(self) -> None:
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self) -> "SerialTransport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Driver of the Prior ProScan III + H117 XY stage over a `SerialTransport`.

Speaks protocols/prior.py. Positions are µm at the API and integer user units
(`RES,s` µm) on the wire. Every wait goes through the transport's clock.

Rules the driver keeps:
- before each request it drops stale bytes (`discard_input`): an `R` owed by an
  earlier move is accounted for, an `E,n` left by a move sent with `wait=False` is
  raised at the next call, anything else is garbage and dropped (resynchronisation);
- `E,n` → `DeviceReportedError` (code and the manual's name); a reply that does not
  parse → `ProtocolError` naming the port and the last exchange;
- idempotent queries (and setters, and stops) are retried after a timeout or an
  unparsable reply, as `retry` (a `RetryPolicy`) says: back-off on the clock, each retry
  counted in `transport.retries` and logged to `rig.retry`;
- a move is never blindly resent: when its `R` is lost or garbled the driver asks `$` and
  the position (`PS` / `PZ`): at the target, the move is done; idle at its start, it never
  ran and is sent once more (as an absolute `G` for XY); still moving past its timeout
  (computed from distance, speed and acceleration) or idle elsewhere, the stage is
  stopped with `K` and the error raised.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence, TypeVar

from protocols import prior as P

from .errors import DeviceError, DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from .transport import NO_RETRY, RetryPolicy, SerialTransport, note_retry

if TYPE_CHECKING:
    from .config import StageConfig

log = logging.getLogger(__name__)
T = TypeVar("T")
_MAX_BLOCK_LINES = 64
STRING_PARSE = 4  # E,4: the controller could not parse the request, and did nothing (manual §4.2)


@dataclass(frozen=True)
class StageState:
    """What `initialise` found (and set) on the controller."""

    version: str
    resolution_um: float
    speed_percent: int
    acceleration_percent: int
    has_focus: bool = False
    focus_resolution_um: float | None = None


class PriorStage:
    """A Prior ProScan III + H117 XY stage: `initialise`, `move_to`, `move_by`,
    `position`, `wait_idle`, `stop`, `set_speed`.

    `full_speed_um_s` and `full_acceleration_um_s2` say what SMS = 100 and SAS = 100
    mean on this stage; they turn speeds into percents and bound the move timeouts.
    `travel_um` ((x_min, x_max), (y_min, y_max)) refuses targets off the stage before
    they are sent; `limits` (a `rig.safety.SafetyLimits`) is consulted likewise.

    Focus drive (Z, on the same controller): `initialise` asks `FOCUS` whether one is
    fitted (`has_focus`) and reads its user unit (`RES,z`, 0.1 µm by default); then
    `focus_um()` reads `PZ` and `move_focus_to(z_um)` / `move_focus_by(dz_um)` move it
    with `U,n` / `D,n` (as Micro-Manager's Prior ZStage does), in µm at the API, + up.
    Every focus target is checked against `limits.check_focus` before it is sent.
    """

    def __init__(
        self,
        transport: SerialTransport,
        *,
        resolution_um: float | None = 1.0,
        speed_percent: int | None = 100,
        full_speed_um_s: float = 5000.0,
        full_acceleration_um_s2: float = 25000.0,
        travel_um: Sequence[Sequence[float]] | None = None,
        limits: object | None = None,
        device: str = "stage",
        poll_s: float = 0.02,
        move_timeout_factor: float = 2.0,
        move_timeout_margin_s: float = 1.0,
        confirm_idle_after_move: bool = True,
        focus_full_speed_um_s: float = 300.0,
        focus_full_acceleration_um_s2: float = 3000.0,
        retry: RetryPolicy | None = None,
    ) -> None:
        if resolution_um is not None and not resolution_um > 0:
            raise ValueError(f"{transport.name}: resolution_um must be > 0, got {resolution_um}")
        if speed_percent is not None and not 1 <= speed_percent <= 100:
            raise ValueError(f"{transport.name}: speed_percent must be 1..100, got {speed_percent}")
        if not (full_speed_um_s > 0 and full_acceleration_um_s2 > 0 and poll_s > 0):
            raise ValueError(f"{transport.name}: full speed, acceleration and poll_s must be > 0")
        self.transport = transport
        self.clock = transport.clock
        self.retry = retry or RetryPolicy()
        self.device = device
        self.limits = limits
        self.travel_um = tuple(tuple(float(v) for v in r) for r in travel_um) if travel_um else None
        self.full_speed_um_s = float(full_speed_um_s)
        self.full_acceleration_um_s2 = float(full_acceleration_um_s2)
        self.poll_s = poll_s
        self.move_timeout_factor = move_timeout_factor
        self.move_timeout_margin_s = move_timeout_margin_s
        self.confirm_idle_after_move = confirm_idle_after_move
        self._wanted_resolution_um = resolution_um
        self._wanted_speed_percent = speed_percent
        # Until initialise() reads them, assume the controller's defaults.
        self.resolution_um = resolution_um or 1.0
        self.speed_percent = speed_percent or 100
        self.acceleration_percent = 100
        self._owed_r = 0  # end-of-move R's of moves sent with wait=False
        self._deferred: DeviceError | None = None
        self._known_um: tuple[float, float] | None = None
        self._move_deadline_s = -math.inf
        self.has_focus = False
        self.focus_resolution_um = 0.1
        self._known_focus: int | None = None  # focus position (user units) after our last move or PZ
        self.focus_full_speed_um_s = float(focus_full_speed_um_s)
        self.focus_full_acceleration_um_s2 = float(focus_full_acceleration_um_s2)

    @classmethod
    def from_config(cls, transport: SerialTransport, config: "StageConfig", *, limits: object | None = None,
                    **kwargs: object) -> "PriorStage":
        """A driver set up from the rig configuration's `[stage]` table."""
        return cls(transport, resolution_um=config.resolution_um, speed_percent=config.speed_percent,
                   travel_um=((config.travel_x_um.min, config.travel_x_um.max),
                              (config.travel_y_um.min, config.travel_y_um.max)),
                   limits=limits, **kwargs)

    # ------------------------------------------------------------------ set-up

    def initialise(self) -> StageState:
        """Standard mode (`COMP,0`), firmware version, resolution (`RES,s`), speed (`SMS`), `SAS`."""
        self._ack(P.encode_command("COMP", 0))
        version = self._query(P.encode_command("VERSION"), P.parse_version)
        resolution = self._steady_query(P.encode_command("RES", "s"), P.parse_float)
        wanted = self._wanted_resolution_um
        if wanted is not None and not math.isclose(resolution, wanted, rel_tol=1e-9):
            self._ack(P.encode_set_resolution(wanted))
            resolution = self._query(P.encode_command("RES", "s"), P.parse_float)
            if not math.isclose(resolution, wanted, rel_tol=1e-6):
                raise ProtocolError(f"resolution set to {wanted} µm but reads back {resolution}",
                                    port=self.transport.name, last_exchange=self.transport.last_exchange)
        if not resolution > 0:
            raise ProtocolError(f"controller reports resolution {resolution} µm", port=self.transport.name,
                                last_exchange=self.transport.last_exchange)
        self.resolution_um = resolution
        speed = self._query(P.encode_command("SMS"), P.parse_int)
        target_speed = self._wanted_speed_percent
        if target_speed is None and speed > 100:
            target_speed = 100  # Micro-Manager's rule: clamp values above 100 at start-up
        if target_speed is not None and speed != target_speed:
            self._ack(P.encode_command("SMS", target_speed))
            speed = target_speed
        self.speed_percent = speed
        self.acceleration_percent = self._query(P.encode_command("SAS"), P.parse_int)
        self.has_focus = self._detect_focus()
        if self.has_focus:
            self.focus_resolution_um = self._steady_query(P.encode_command("RES", "z"), P.parse_float)
            if not self.focus_resolution_um > 0:
                raise ProtocolError(f"controller reports focus resolution {self.focus_resolution_um} µm",
                                    port=self.transport.name, last_exchange=self.transport.last_exchange)
        return StageState(version.text, self.resolution_um, self.speed_percent, self.acceleration_percent,
                          self.has_focus, self.focus_resolution_um if self.has_focus else None)

    def _steady_query(self, request: bytes, parser):  # type: ignore[no-untyped-def]
        """A setting read at start-up until two reads agree (three, median, when they differ): a reply has no
        checksum, and one flipped bit (`0.1` → `0.0`, campaign seed 1 oocyte 11 trial 4) would scale every
        move after it."""
        return _agreed(lambda: self._query(request, parser))

    def _detect_focus(self) -> bool:
        """`FOCUS`: a drive named (fitted) or `FOCUS = NONE`; a controller that refuses it has none."""
        try:
            return self._block(P.encode_command("FOCUS"), P.parse_focus_info).fitted
        except DeviceReportedError:
            return False

    def stage_info(self) -> P.StageInfo:
        """The `STAGE` block (stage name, MICROSTEPS/MICRON …)."""
        return self._block(P.encode_command("STAGE"), P.parse_stage_info)

    # ------------------------------------------------------------------ motion

    def move_to(self, x_um: float, y_um: float, *, wait: bool = True) -> None:
        """Absolute move; with `wait`, blocks until the move's `R` (and `$` idle)."""
        self._check_target(x_um, y_um)
        start = self._known_um if self._known_um is not None else self.position()
        x, y = self._units(x_um), self._units(y_um)
        target = (x * self.resolution_um, y * self.resolution_um)
        distance = math.hypot(target[0] - start[0], target[1] - start[1])
        self._move(P.encode_move_to(x, y), distance, target, wait)

    def move_by(self, dx_um: float, dy_um: float, *, wait: bool = True) -> None:
        """Relative move; with `wait`, blocks until the move's `R` (and `$` idle)."""
        dx, dy = self._units(dx_um), self._units(dy_um)
        start = self._known_um
        if self.travel_um is not None or self.limits is not None:
            start = start if start is not None else self.position()
        target = None
        if start is not None:
            target = (start[0] + dx * self.resolution_um, start[1] + dy * self.resolution_um)
            self._check_target(*target)
        distance = math.hypot(dx, dy) * self.resolution_um
        self._move(P.encode_move_by(dx, dy), distance, target, wait)

    def move_timeout_s(self, distance_um: float) -> float:
        """How long a move of `distance_um` may take before it counts as lost."""
        v = self.full_speed_um_s * self.speed_percent / 100.0
        a = self.full_acceleration_um_s2 * self.acceleration_percent / 100.0
        return self._timeout_s(distance_um, v, a)

    def wait_idle(self, timeout_s: float | None = None) -> None:
        """Poll `$` through the clock until X and Y are idle; DeviceTimeout past the deadline."""
        now = self.clock.now()
        deadline = now + timeout_s if timeout_s is not None else max(self._move_deadline_s,
                                                                       now + self.transport.timeout_s)
        while True:
            status = self._query(P.encode_command("$"), P.parse_status)
            if not status.stage_busy:
                return
            if self.clock.now() >= deadline:
                raise DeviceTimeout(f"stage still moving ($ = {int(status.bits)}) after the wait",
                                    port=self.transport.name, last_exchange=self.transport.last_exchange)
            self.clock.sleep(self.poll_s)

    def is_moving(self) -> bool:
        return self._query(P.encode_command("$"), P.parse_status).stage_busy

    def stop(self, *, controlled: bool = False) -> None:
        """`K` (at once) or `I` (decelerate); both empty the controller's queue."""
        request = P.encode_command("I" if controlled else "K")
        self._exchange(request, P.parse_move_done, retry=True, skip_r=False)
        self._owed_r = 0  # the aborted moves' R's will not come (or are dropped as stale)
        self._known_um = None
        self._known_focus = None
        self._move_deadline_s = -math.inf

    # ------------------------------------------------------------------ focus drive

    def focus_um(self) -> float:
        """Focus drive position (µm, + up), from `PZ`."""
        self._require_focus()
        self._known_focus = self._steady_focus_units()
        return self._known_focus * self.focus_resolution_um

    def _steady_focus_units(self) -> int:
        """`PZ`, once when it agrees with where our last focus move left the drive, else until two reads
        agree (three, median, when they differ): a flipped digit in a reply with no checksum would
        otherwise become the base of the next relative `U`/`D`."""
        first = self._query(P.encode_command("PZ"), P.parse_int)
        if self._known_focus is not None and first == self._known_focus:
            return first
        second = self._query(P.encode_command("PZ"), P.parse_int)
        if first == second:
            return first
        return sorted((first, second, self._query(P.encode_command("PZ"), P.parse_int)))[1]

    def move_focus_to(self, z_um: float) -> None:
        """Absolute focus move (µm): checked against the focus limit, sent as `U`/`D` from where
        the focus is (known after our last move, else read with `PZ`), waited for."""
        self._require_focus()
        self._check_focus(z_um)
        here = self._known_focus if self._known_focus is not None else self._steady_focus_units()
        target = self._focus_units(z_um)
        if target != here:
            self._known_focus = None
            self._focus_move(here, target)
        self._known_focus = target

    def move_focus_by(self, dz_um: float) -> None:
        """Relative focus move (µm, + up): the target is checked before `U`/`D` is sent."""
        self._require_focus()
        self.move_focus_to(self.focus_um() + dz_um)

    def focus_move_timeout_s(self, distance_um: float) -> float:
        """How long a focus move of `distance_um` may take before it counts as lost."""
        return self._timeout_s(distance_um, self.focus_full_speed_um_s, self.focus_full_acceleration_um_s2)

    def _timeout_s(self, distance_um: float, speed_um_s: float, accel_um_s2: float) -> float:
        """The margin plus the factor times a rest-to-rest trapezoidal move's duration."""
        v, a, d = speed_um_s, accel_um_s2, abs(distance_um)
        expected = 2 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a
        return self.move_timeout_margin_s + self.move_timeout_factor * expected

    def _require_focus(self) -> None:
        if not self.has_focus:
            raise DeviceError("no focus drive fitted on this controller", port=self.transport.name)

    def _focus_units(self, value_um: float) -> int:
        try:
            return P.um_to_user_units(value_um, self.focus_resolution_um)
        except ValueError as exc:
            raise ValueError(f"{self.transport.name}: {exc}") from None

    def _check_focus(self, z_um: float) -> None:
        if not math.isfinite(z_um):
            raise SafetyLimitError(f"refused: focus target {z_um} µm is not finite", port=self.device)
        if self.limits is not None and hasattr(self.limits, "check_focus"):
            self.limits.check_focus(self.device, z_um)

    def _focus_move(self, here: int, target: int) -> None:
        """Send `U,n`/`D,n` from `here` to `target` (user units), wait for its `R`, then for `$`
        to show Z idle. A lost or garbled `R` is settled by asking `$` and `PZ` (never resent
        blindly: `U`/`D` are relative)."""
        t = self.transport
        request = P.encode_focus_by(target - here)
        timeout = self.focus_move_timeout_s(abs(target - here) * self.focus_resolution_um)
        for sent in range(2):
            with t.lock:
                self._resync()
                t.write(request)
                deadline = self.clock.now() + timeout
                try:
                    reply = self._move_reply(deadline)
                except (DeviceTimeout, ProtocolError) as exc:
                    where = self._settle_lost_move(request, exc, lambda: (_agreed(self._query_pz),), (target,), (here,),
                                                   busy=lambda st: st.focus_busy, may_resend=sent == 0)
                    if where == "resend":
                        continue
                    reply = None
            break
        if isinstance(reply, P.ErrorReply):
            raise self._device_error(reply)
        while self._query(P.encode_command("$"), P.parse_status).focus_busy:
            if self.clock.now() >= deadline:
                raise DeviceTimeout("focus still moving after its R", port=t.name, last_exchange=t.last_exchange)
            self.clock.sleep(self.poll_s)

    def _query_pz(self) -> int:
        return self._query(P.encode_command("PZ"), P.parse_int)

    def _settle_lost_move(self, request: bytes, exc: DeviceError, where: Callable[[], tuple[int, ...]],
                          target: tuple[int, ...] | None, start: tuple[int, ...] | None, *,
                          busy: Callable[[P.MotionStatus], bool], may_resend: bool) -> str:
        """A move's `R` was lost or garbled: ask the controller whether it still moves and where
        it is, and decide. Returns "done" (it is at the target: the `R` was lost), "resend"
        (idle at its start: the move never ran, and may be sent once more); otherwise stops
        the stage and raises (still moving past its deadline, or idle somewhere else)."""
        t = self.transport
        note_retry(t, self.retry, 1, request, f"{exc}; asking where the stage is", drain=False)
        try:
            status = self._query(P.encode_command("$"), P.parse_status)
            if busy(status):
                raise exc
            here = where()
        except DeviceError:
            self._emergency_stop()
            raise exc from None
        if target is not None and all(abs(h - g) <= 1 for h, g in zip(here, target)):
            log.warning("%s: the reply to %r was lost; the stage is at its target %s", t.name, request, here)
            return "done"
        if may_resend and start is not None and all(abs(h - s0) <= 1 for h, s0 in zip(here, start)):
            log.warning("%s: %r did not run (idle at its start %s); sending it once more", t.name, request, here)
            return "resend"
        self._emergency_stop()
        raise ProtocolError(f"the reply to {request!r} was lost ({exc}) and the stage rests at {here}, "
                            f"not at its target {target}", port=t.name, last_exchange=t.last_exchange) from exc

    # ------------------------------------------------------------------ queries and settings

    def position(self) -> tuple[float, float]:
        """Stage position (µm), from `PS`."""
        pos = self._query(P.encode_command("PS"), lambda line: P.parse_position(line, axes=2))
        here = (pos.x * self.resolution_um, pos.y * self.resolution_um)
        if self._owed_r == 0:
            self._known_um = here
        return here

    def set_speed(self, speed_um_s: float) -> int:
        """Maximum XY speed (µm/s) → `SMS` percent of `full_speed_um_s`; returns the percent sent."""
        if self.limits is not None:
            self.limits.check_speed(self.device, speed_um_s)
        if not (math.isfinite(speed_um_s) and 0 < speed_um_s <= self.full_speed_um_s):
            raise ValueError(f"{self.transport.name}: speed {speed_um_s} µm/s is outside "
                             f"(0, {self.full_speed_um_s:g}] µm/s")
        percent = max(1, min(100, round(100.0 * speed_um_s / self.full_speed_um_s)))
        self._ack(P.encode_command("SMS", percent))
        self.speed_percent = percent
        return percent

    def redefine_position(self, x_um: float = 0.0, y_um: float = 0.0) -> None:
        """`PS,x,y`: call the current position (x, y) without moving (refused while moving)."""
        self._ack(P.encode_set_position(self._units(x_um), self._units(y_um)))
        self._known_um = None

    @property
    def speed_um_s(self) -> float:
        return self.full_speed_um_s * self.speed_percent / 100.0

    def close(self) -> None:
        self.transport.close()

    # ------------------------------------------------------------------ internals

    def _units(self, value_um: float) -> int:
        try:
            return P.um_to_user_units(value_um, self.resolution_um)
        except ValueError as exc:
            raise ValueError(f"{self.transport.name}: {exc}") from None

    def _check_target(self, x_um: float, y_um: float) -> None:
        if not (math.isfinite(x_um) and math.isfinite(y_um)):
            raise SafetyLimitError(f"refused: target ({x_um}, {y_um}) µm is not finite", port=self.device)
        if self.travel_um is not None:
            for axis, value, (lo, hi) in zip("xy", (x_um, y_um), self.travel_um):
                if not lo <= value <= hi:
                    raise SafetyLimitError(
                        f"refused: {axis} = {value:.2f} µm is outside the stage travel [{lo:g}, {hi:g}] µm",
                        port=self.device)
        if self.limits is not None:
            self.limits.check_position(self.device, (x_um, y_um))

    def _move(self, request: bytes, distance_um: float, target: tuple[float, float] | None, wait: bool) -> None:
        timeout = self.move_timeout_s(distance_um)
        t = self.transport
        start = self._known_um
        for sent in range(2):
            with t.lock:
                self._resync()
                t.write(request)
                self._move_deadline_s = max(self._move_deadline_s, self.clock.now()) + timeout
                self._known_um = None
                if not wait:
                    self._owed_r += 1
                    return
                try:
                    reply = self._move_reply(self._move_deadline_s)
                except (DeviceTimeout, ProtocolError) as exc:
                    if target is None:
                        self._emergency_stop()
                        raise
                    goal = (self._units(target[0]), self._units(target[1]))
                    begin = None if start is None else (self._units(start[0]), self._units(start[1]))
                    decided = self._settle_lost_move(request, exc, lambda: _agreed(self._query_ps), goal, begin,
                                                     busy=lambda st: st.stage_busy, may_resend=sent == 0)
                    if decided == "resend":
                        request = P.encode_move_to(*goal)  # absolute, from a known rest: safe to send again
                        continue
                    reply = None
            break
        if isinstance(reply, P.ErrorReply):
            raise self._device_error(reply)
        if self.confirm_idle_after_move:
            self.wait_idle()
        self._known_um = target

    def _query_ps(self) -> tuple[int, int]:
        pos = self._query(P.encode_command("PS"), lambda line: P.parse_position(line, axes=2))
        return (pos.x, pos.y)

    def _move_reply(self, deadline_s: float) -> object:
        """Our move's `R` (or error reply), read by `deadline_s` (the caller holds the lock).

        Moves sent earlier with wait=False end first: their R's come before ours and are
        skipped. A silent or garbled reply raises (DeviceTimeout / ProtocolError) for the
        caller to settle by asking the controller."""
        t = self.transport
        while True:
            line = t.read_until(P.TERMINATOR, timeout_s=max(deadline_s - self.clock.now(), 0.0))
            if line == b"R\r" and self._owed_r > 0:
                self._owed_r -= 1
                continue
            break
        return self._parse(line, P.parse_move_done)

    def _emergency_stop(self) -> None:
        """A move went silent: stop the stage (best effort) before reporting it."""
        try:
            self.transport.write(P.encode_command("K"))
            self.transport.read_until(P.TERMINATOR)
        except DeviceError as exc:
            log.warning("%s: stop after a silent move failed: %s", self.transport.name, exc)
        self._owed_r = 0
        self._known_um = None
        self._known_focus = None

    def _ack(self, request: bytes) -> None:
        self._exchange(request, P.parse_ack, retry=True)

    def _query(self, request: bytes, parse: Callable[[bytes], T | P.ErrorReply]) -> T:
        return self._exchange(request, parse, retry=True)

    def _exchange(self, request: bytes, parse: Callable[[bytes], T | P.ErrorReply], *, retry: bool,
                  skip_r: bool = True) -> T:
        policy = self.retry if retry else NO_RETRY
        t = self.transport
        for attempt in range(1, policy.attempts + 1):
            with t.lock:
                self._resync()
                t.write(request)
                try:
                    line = t.read_until(P.TERMINATOR)
                    skipped = 0
                    # An R is never the answer to a query or a setter: it is a move's, late.
                    while skip_r and line == b"R\r" and skipped < self._owed_r + 2:
                        self._owed_r = max(0, self._owed_r - 1)
                        skipped += 1
                        line = t.read_until(P.TERMINATOR)
                    reply = self._parse(line, parse)
                except (DeviceTimeout, ProtocolError) as exc:
                    if attempt < policy.attempts:
                        note_retry(t, policy, attempt, request, exc, drain=False)
                        continue
                    raise
            if isinstance(reply, P.ErrorReply) and reply.code == STRING_PARSE and attempt < policy.attempts:
                # the controller could not read the request (garbled on the way): it did nothing
                note_retry(t, policy, attempt, request, f"E,{reply.code} {reply.text}", drain=False)
                continue
            if isinstance(reply, P.ErrorReply):
                raise self._device_error(reply)
            return reply
        raise AssertionError("unreachable")  # pragma: no cover

    def _block(self, request: bytes, parse: Callable[[list[bytes]], T | P.ErrorReply]) -> T:
        t = self.transport
        policy = self.retry
        for attempt in range(1, policy.attempts + 1):
            with t.lock:
                self._resync()
                t.write(request)
                lines: list[bytes] = []
                try:
                    while True:
                        line = t.read_until(P.TERMINATOR)
                        if not lines and line == b"R\r":
                            continue
                        lines.append(line)
                        if P.is_block_end(line) or (len(lines) == 1 and P.parse_error(line)):
                            break
                        if len(lines) > _MAX_BLOCK_LINES:
                            raise ProtocolError(f"no END within {_MAX_BLOCK_LINES} lines",
                                                port=t.name, last_exchange=t.last_exchange)
                    reply = self._parse(lines, parse)
                except (DeviceTimeout, ProtocolError) as exc:
                    if attempt < policy.attempts:
                        note_retry(t, policy, attempt, request, exc, drain=False)
                        continue
                    raise
            if isinstance(reply, P.ErrorReply):
                raise self._device_error(reply)
            return reply
        raise AssertionError("unreachable")  # pragma: no cover

    def _parse(self, data, parse):
        try:
            return parse(data)
        except P.PriorParseError as exc:
            raise ProtocolError(f"reply does not parse ({exc})", port=self.transport.name,
                                last_exchange=self.transport.last_exchange) from None

    def _resync(self) -> None:
        """Drop stale input: owed R's are settled, a deferred E,n is raised, garbage is dropped."""
        if self._deferred is not None:
            error, self._deferred = self._deferred, None
            raise error
        junk = self.transport.discard_input()
        if not junk:
            return
        for line in junk.split(P.TERMINATOR)[:-1] if junk.endswith(P.TERMINATOR) else junk.split(P.TERMINATOR):
            if line == b"R" and self._owed_r > 0:
                self._owed_r -= 1
                continue
            error = P.parse_error(line)
            if error is not None and self._owed_r > 0:
                self._owed_r -= 1
                self._deferred = self._device_error(error, "an earlier move was refused")
                continue
            if line:
                log.info("%s: discarded %r before a request", self.transport.name, line)
        if self._deferred is not None:
            error, self._deferred = self._deferred, None
            raise error

    def _device_error(self, reply: P.ErrorReply, context: str = "the controller refused") -> DeviceReportedError:
        return DeviceReportedError(f"{context}: E,{reply.code} {reply.text}", code=reply.code, text=reply.text,
                                   port=self.transport.name, last_exchange=self.transport.last_exchange)


def _agreed(read: Callable[[], T]) -> T:
    """A reading taken until two agree (three, the median of each part, when they differ): a reply has no checksum,
    and one flipped bit becomes a setting (`0.1` → `0.0`, campaign 11 4) or where a lost move's stage is believed to
    rest (`PZ` 10 read as 12: a run ended, campaign 62 0 at ff70b43)."""
    first, second = read(), read()
    if first == second:
        return first
    third = read()
    if isinstance(first, tuple):
        return tuple(sorted(parts)[1] for parts in zip(first, second, third))  # type: ignore[return-value]
    return sorted((first, second, third))[1]  # type: ignore[type-var]

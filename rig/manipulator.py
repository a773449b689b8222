"""Driver for a Siskiyou MC-2000 micromanipulator controller (MicroMo MVP 2001 nodes) over a SerialTransport.

One controller per manipulator (the rig has two, holding and injection, each on its
own port), four axes: `t` (the diagonal approach axis, node 1), `x` (2), `y` (3),
`z` (4). Positions are in micrometres at this API and encoder counts on the wire
(`counts_per_um`, 198.472 by default: the manufacturer's 198 472 counts per mm).

The wire's two framing details are switches matching the controller's (design/
protocols.md §2.2): `echo` (the controller repeats each request; the driver reads it
back and checks it, which also keeps silent set commands in step) and
`leading_terminator` (each reply is preceded by CRLF). With `acknowledgements` the
driver turns on `OK 1` and expects `ok` after every set command.

Error policy: before each request, stale bytes are discarded (resynchronisation).
Queries (`pos`, `st`) and idempotent settings (`la`, `sp`, `ac`, `ab`, `en`) are retried
after a garbled or missing reply as `retry` (a `RetryPolicy`) says (back-off on the clock,
each retry counted in `transport.retries` and logged to `rig.retry`); `m` (start motion)
is never resent blindly: if its echo does not come back the driver asks every axis's
status and position and sends `m` once more only when all are idle short of their
targets. A fault bit in a status word is read twice before it counts (one garbled word
never ends a run), and the `pos` a relative move starts from is read until two agree (or once,
when it agrees with where the driver saw the axis come to rest).
A node that trips (following error, drive disabled) or stops at a limit during
`wait_idle` raises DeviceReportedError with the status word; a move that does not end
in time is aborted (`ab`) and raises DeviceTimeout.

After a following-error trip the driver does not re-enable the axis by itself: the
protocol documents `EN` and the clients' recovery (`AB`, 33 ms, `EN`: EN is refused
while the latch is set; design/protocols.md §2.3–2.4, what `initialise` sends), but not
where an enabled drive servos to after it: if `AB` leaves the commanded position where
the profile was (up to the following-error limit `FD` ahead of the tip, in the push's
direction) the servo would close that gap at once, into the cell. So a retract on the
tripped axis fails and the orchestrator's fallback withdraws along the approach axis;
re-enabling waits for the manual's answer (or a bench measurement of `POS` before and
after `AB`+`EN` on a tripped node).

Waiting for a move: the driver knows where each axis came to rest and its own profile
(SP, AC/DC), so it sleeps through the polls that could only answer "moving" (the first
poll is the first `poll_s` tick at or after the move's expected end, of its trapezoidal
profile), then polls `st` every `poll_s`, and only the axes still moving. An axis already at rest at its
target is left out of the move altogether (no `la`, not in `m`). Where an axis rests is
known only after a move the driver saw end cleanly; an abort, a fault, a timeout or a
move not waited for forgets it, and the next move asks `pos` first.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable, Mapping

from protocols import mvp2001 as mvp
from protocols.mvp2001 import Status

from .clock import Clock
from .errors import DeviceError, DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from .transport import NO_RETRY, RetryPolicy, SerialTransport, note_retry

if TYPE_CHECKING:
    from .config import ManipulatorConfig
    from .safety import SafetyLimits

log = logging.getLogger(__name__)

DEFAULT_NODES: dict[str, int] = {"t": 1, "x": 2, "y": 3, "z": 4}
COUNTS_PER_UM = 198.472
SP_UNIT_COUNTS_S = 2000.0 / 60.0
"""Counts/s per SP unit [INFERRED]: 1 rpm of a 500-line quadrature encoder at SR = 500 µs (§2.3)."""
SAMPLE_PERIOD_S = 500e-6
"""The servo's sample period SR [INFERRED]: one AC/DC unit is one SP unit gained per period (§2.3)."""
_FAULT_BITS = {
    Status.FOLLOWING_ERROR: "following error",
    Status.DRIVE_DISABLED: "drive disabled",
    Status.E_STOP: "emergency stop",
    Status.RANGE_LIMIT: "range limit",
    Status.POSITIVE_LIMIT: "positive limit switch",
    Status.NEGATIVE_LIMIT: "negative limit switch",
}


@dataclass(frozen=True)
class AxisStatus:
    """One axis's status word, decoded."""

    axis: str
    status: Status

    @property
    def moving(self) -> bool:
        return bool(self.status & Status.MOVE_IN_PROGRESS)

    @property
    def enabled(self) -> bool:
        return not self.status & Status.DRIVE_DISABLED

    def faults(self) -> list[str]:
        return [name for bit, name in _FAULT_BITS.items() if self.status & bit]


class SiskiyouManipulator:
    """A 4-axis MX7600 manipulator on an MC-2000 controller; µm in, µm out."""

    def __init__(
        self,
        transport: SerialTransport,
        *,
        clock: Clock | None = None,
        counts_per_um: float = COUNTS_PER_UM,
        nodes: Mapping[str, int] | None = None,
        echo: bool = True,
        leading_terminator: bool = True,
        terminator: bytes = mvp.CRLF,
        acknowledgements: bool = False,
        speed_sp: int = 1000,
        accel_ac: int = 25,
        max_speed_sp: int = 4000,
        poll_s: float = 0.02,
        approach_axis: str = "t",
        withdraw_sign: int = -1,
        workspace_um: Mapping[str, tuple[float, float]] | None = None,
        move_timeout_s: float = 120.0,
        sp_unit_counts_s: float = SP_UNIT_COUNTS_S,
        sample_period_s: float = SAMPLE_PERIOD_S,
        skip_resting_axes: bool = True,
        limits: "SafetyLimits | None" = None,
        device: str | None = None,
        check_target: Callable[[dict[str, float]], None] | None = None,
        retry: RetryPolicy | None = None,
    ) -> None:
        self.transport = transport
        self.retry = retry or RetryPolicy()
        self.arrival_counts = 10  # an axis this close to its target (~0.05 µm) has arrived
        self.clock = clock if clock is not None else transport.clock
        if counts_per_um <= 0:
            raise ValueError(f"{transport.name}: counts_per_um must be > 0, got {counts_per_um}")
        self.counts_per_um = float(counts_per_um)
        self.nodes = dict(DEFAULT_NODES if nodes is None else nodes)
        if not self.nodes or any(not 1 <= n <= mvp.MAX_NODE for n in self.nodes.values()):
            raise ValueError(f"{transport.name}: node numbers must be 1..{mvp.MAX_NODE}, got {self.nodes}")
        if approach_axis not in self.nodes:
            raise ValueError(f"{transport.name}: approach axis {approach_axis!r} is not one of {sorted(self.nodes)}")
        if withdraw_sign not in (-1, 1):
            raise ValueError(f"{transport.name}: withdraw_sign must be -1 or +1, got {withdraw_sign}")
        if not 0 < speed_sp <= max_speed_sp:
            raise SafetyLimitError(f"speed SP {speed_sp} outside 1..{max_speed_sp}", port=transport.name)
        self.echo = echo
        self.leading_terminator = leading_terminator
        self.terminator = terminator
        self.acknowledgements = acknowledgements
        self.speed_sp = int(speed_sp)
        self.accel_ac = int(accel_ac)
        self.max_speed_sp = int(max_speed_sp)
        self.poll_s = float(poll_s)
        self.approach_axis = approach_axis
        self.withdraw_sign = withdraw_sign
        self.workspace_um = dict(workspace_um or {})
        self.move_timeout_s = float(move_timeout_s)
        self.sp_unit_counts_s = float(sp_unit_counts_s)
        self.sample_period_s = float(sample_period_s)
        # an axis already resting at its target is left out of a move (False: always resend;
        # for a controller whose axes may also be moved by hand)
        self.skip_resting_axes = skip_resting_axes
        # counts at which each axis is known to be at rest, with that target loaded (LA)
        self._rest_counts: dict[str, int] = {}
        # axes of the move in flight, with the clock time it is expected to end
        self._expected_end_s: float | None = None
        self._targets_in_flight: dict[str, int] = {}
        self.limits = limits
        self.device = device or transport.name
        # Called with every move's targets (µm, this manipulator's own axes) before any byte
        # leaves; the composition root maps them to the bench frame for the safety limits.
        self.check_target = check_target
        if limits is not None:
            limits.check_speed(self.device, self.speed_um_s)

    @classmethod
    def from_config(cls, transport: SerialTransport, config: "ManipulatorConfig", *,
                    limits: "SafetyLimits | None" = None, device: str | None = None,
                    **kwargs: object) -> "SiskiyouManipulator":
        """A driver set up from the rig configuration's `[holding]` / `[injection]` table."""
        return cls(transport, counts_per_um=config.counts_per_um, echo=config.echo,
                   leading_terminator=config.leading_terminator,
                   nodes={"t": config.node_t, "x": config.node_x, "y": config.node_y, "z": config.node_z},
                   speed_sp=config.speed, accel_ac=config.acceleration, limits=limits, device=device,
                   **kwargs)  # type: ignore[arg-type]

    @property
    def speed_um_s(self) -> float:
        """The profile speed SP in µm/s (with the inferred SP scale)."""
        return self.speed_sp * self.sp_unit_counts_s / self.counts_per_um

    @property
    def accel_um_s2(self) -> float:
        """The profile acceleration AC (= DC) in µm/s² (with the inferred scales)."""
        return max(self.accel_ac, 1) * self.sp_unit_counts_s / self.sample_period_s / self.counts_per_um

    def expected_move_s(self, distance_um: float) -> float:
        """How long a move of `distance_um` from rest to rest takes on the trapezoidal profile."""
        d, v, a = abs(distance_um), self.speed_um_s, self.accel_um_s2
        if d == 0.0:
            return 0.0
        if d <= v * v / a:  # triangular: never reaches SP
            return 2.0 * (d / a) ** 0.5
        return d / v + v / a

    @property
    def name(self) -> str:
        return self.transport.name

    # -- public API ----------------------------------------------------------------

    def initialise(self) -> None:
        """Abort, enable each node (AB, 33 ms, EN, as EPICS does), set speed and acceleration, check."""
        all_nodes = tuple(self.nodes.values())
        self._forget()
        if self.acknowledgements:
            self._command(all_nodes, "ok", 1, retry=True, acknowledged=False)
        self._command(all_nodes, "ab", retry=True)
        self.clock.sleep(0.033)
        self._command(all_nodes, "en", retry=True)
        self._command(all_nodes, "sp", self.speed_sp, retry=True)
        self._send_acceleration(self.accel_ac)
        statuses = {}
        for axis in self.nodes:
            status, _ = self._confirmed_faults(axis, self.status(axis))
            if not status.enabled:
                status = self.status(axis)
            statuses[axis] = status
            if not status.enabled or status.faults():
                raise DeviceReportedError(
                    f"axis {axis} did not come up: {', '.join(status.faults())} (status 0x{int(status.status):04X})",
                    code=status.faults()[0], text=f"0x{int(status.status):04X}", port=self.name,
                    last_exchange=self.transport.last_exchange)
        for axis in self.nodes:  # where each axis rests: the first move's start, read until two reads agree
            if not statuses[axis].moving:  # (a rest misread here would be trusted by every move after it)
                self._rest_counts[axis] = self._steady_position_counts(axis)

    def set_acceleration(self, accel_ac: int) -> None:
        """The profile acceleration AC and deceleration DC of every axis, for the moves that follow.

        Why: a move of 1–3 µm never reaches SP, so its time is the acceleration's (2√(d/a))."""
        if not 0 < int(accel_ac) == accel_ac:
            raise ValueError(f"{self.name}: acceleration AC must be a positive integer, got {accel_ac!r}")
        self._send_acceleration(int(accel_ac))
        self.accel_ac = int(accel_ac)

    def _send_acceleration(self, accel_ac: int) -> None:
        """AC, then DC the same, to every node (initialise and set_acceleration)."""
        all_nodes = tuple(self.nodes.values())
        self._command(all_nodes, "ac", accel_ac, retry=True)
        self._command(all_nodes, "dc", accel_ac, retry=True)

    def position(self) -> dict[str, float]:
        """Every axis's position in µm, each read as a relative move's start is (`_steady_position_counts`):
        the MVP's hex reply has no checksum, and one flipped bit can still be a hex digit (a tip read
        337 mm away), so a value is taken once when it agrees with where the axis was seen to rest, else
        when two reads agree."""
        return {axis: self._steady_position_counts(axis) / self.counts_per_um for axis in self.nodes}

    def status(self, axis: str) -> AxisStatus:
        return AxisStatus(axis, Status(self._query(self._node(axis), "st") & 0xFFFF))

    def move_to(self, axes_um: Mapping[str, float] | None = None, *, x: float | None = None, y: float | None = None,
                z: float | None = None, t: float | None = None, wait: bool = True,
                timeout_s: float | None = None) -> None:
        """Move the named axes to absolute positions (µm), all starting together; wait unless told not to."""
        targets = dict(axes_um or {})
        for axis, value in (("x", x), ("y", y), ("z", z), ("t", t)):
            if value is not None:
                if axis in targets:
                    raise ValueError(f"{self.name}: axis {axis} given twice")
                targets[axis] = value
        if not targets:
            return
        counts = {}
        for axis, um in targets.items():
            self._node(axis)
            self._check_workspace(axis, um)
            counts[axis] = int(round(um * self.counts_per_um))
        if self.check_target is not None:
            self.check_target(dict(targets))
        moving = {axis: c for axis, c in counts.items()
                  if not self.skip_resting_axes or self._rest_counts.get(axis) != c}
        if not moving:
            return
        start = {axis: self._rest_counts.get(axis) for axis in moving}
        self._forget(moving)
        self._expected_end_s = None
        for axis, c in moving.items():
            self._command((self.nodes[axis],), "la", c, retry=True)
        self._start_motion(moving)
        if all(c0 is not None for c0 in start.values()):  # else: poll from the start
            duration = max(self.expected_move_s((c - start[a]) / self.counts_per_um)  # type: ignore[operator]
                           for a, c in moving.items())
            self._expected_end_s = self.clock.now() + duration
        self._targets_in_flight.update(moving)
        if wait:
            self.wait_idle(list(moving), timeout_s=timeout_s)

    def move_by(self, axes_um: Mapping[str, float] | None = None, *, wait: bool = True,
                timeout_s: float | None = None, **deltas: float) -> None:
        """Move the named axes by relative distances (µm) from where they are now."""
        steps = dict(axes_um or {}, **deltas)
        here = {axis: self._steady_position_counts(axis) / self.counts_per_um for axis in steps}
        self.move_to({axis: here[axis] + d for axis, d in steps.items()}, wait=wait, timeout_s=timeout_s)

    def withdraw(self, distance_um: float, *, wait: bool = True, timeout_s: float | None = None) -> None:
        """Back off along the approach axis by `distance_um` (≥ 0), away from the cell."""
        if distance_um < 0:
            raise ValueError(f"{self.name}: withdraw distance must be >= 0 µm, got {distance_um}")
        self.move_by({self.approach_axis: self.withdraw_sign * distance_um}, wait=wait, timeout_s=timeout_s)

    def _start_motion(self, moving: dict[str, int]) -> None:
        """`m` to the moving axes (their targets loaded with `la`). Never resent blindly: when its
        echo is lost or garbled the driver asks each axis's status and position. Any axis moving
        (or faulted, which `wait_idle` reports) or every axis at its target: it started. Every axis
        idle short of its target: it did not, and `m` (towards the loaded absolute targets) is
        sent once more."""
        nodes = tuple(self.nodes[a] for a in moving)
        try:
            self._command(nodes, "m", retry=False)
            return
        except ProtocolError as exc:
            note_retry(self.transport, self.retry, 1, b"m", f"{exc}; asking the axes whether they move")
        arrived = 0
        for axis, target in moving.items():
            st = self.status(axis)
            if st.moving or st.faults():
                log.warning("%s: the echo of m was lost; axis %s is moving", self.name, axis)
                return
            arrived += abs(self._query(self.nodes[axis], "pos") - target) <= self.arrival_counts
        if arrived == len(moving):
            log.warning("%s: the echo of m was lost; every axis is at its target", self.name)
            return
        log.warning("%s: m did not start the axes (idle short of their targets); sending it once more", self.name)
        self._command(nodes, "m", retry=False)

    def resting_um(self, axis: str) -> float | None:
        """Where `axis` is known to rest (µm), or None when the driver does not know."""
        counts = self._rest_counts.get(axis)
        return None if counts is None else counts / self.counts_per_um

    def _steady_position_counts(self, axis: str) -> int:
        """Where a relative move starts: one garbled digit never becomes its start. Once when the
        axis is known to rest (after a move the driver saw end) and `pos` agrees with that rest
        within `arrival_counts`; else `pos` read twice (three times, median, when they differ)."""
        node = self._node(axis)
        first = self._query(node, "pos")
        rest = self._rest_counts.get(axis)
        if rest is not None and abs(first - rest) <= self.arrival_counts:
            return first
        second = self._query(node, "pos")
        if first == second:
            return first
        return sorted((first, second, self._query(node, "pos")))[1]

    def _confirmed_faults(self, axis: str, st: AxisStatus) -> tuple[AxisStatus, list[str]]:
        """A fault bit is latched on the node: read the status again, so that one garbled
        status word does not end a run."""
        if not st.faults():
            return st, []
        again = self.status(axis)
        return again, again.faults()

    def stop(self, axes: Iterable[str] | None = None) -> None:
        """Abort motion (`ab`: the nodes ramp down); does not wait."""
        names = list(axes or self.nodes)
        nodes = tuple(self._node(a) for a in names)
        self._forget(names)
        self._command(nodes, "ab", retry=True)

    def wait_idle(self, axes: Iterable[str] | None = None, timeout_s: float | None = None) -> None:
        """Sleep the move's expected duration, then poll `st` through the clock until no axis moves.

        Only axes still moving are polled again. Faults raise; a timeout aborts, then raises.
        """
        names = list(axes or self.nodes)
        timeout = self.move_timeout_s if timeout_s is None else timeout_s
        deadline = self.clock.now() + timeout
        if self._expected_end_s is not None:
            # skip the polls that could only say "moving": the first poll is the first tick of
            # the poll interval at or after the move's expected end
            now = self.clock.now()
            ahead = self._expected_end_s - now
            if ahead > 0:
                first_poll = min(now + math.ceil(ahead / self.poll_s - 1e-9) * self.poll_s, deadline)
                self.clock.sleep(max(0.0, first_poll - now))
        self._expected_end_s = None
        in_flight = self._targets_in_flight
        while True:
            still = []
            for axis in names:
                st, bad = self._confirmed_faults(axis, self.status(axis))
                if bad:
                    self._forget()
                    raise DeviceReportedError(
                        f"axis {axis} stopped: {', '.join(bad)} (status 0x{int(st.status):04X})",
                        code=bad[0], text=f"0x{int(st.status):04X}", port=self.name,
                        last_exchange=self.transport.last_exchange)
                if st.moving:
                    still.append(axis)
                elif axis in in_flight:
                    self._rest_counts[axis] = in_flight.pop(axis)
            if not still:
                return
            names = still
            if self.clock.now() >= deadline:
                try:
                    self.stop(still)
                except DeviceError:
                    log.exception("%s: abort after a move timeout failed", self.name)
                raise DeviceTimeout(f"axes {still} still moving after {timeout:g} s; aborted", port=self.name,
                                    last_exchange=self.transport.last_exchange)
            self.clock.sleep(self.poll_s)

    def _forget(self, axes: Iterable[str] | None = None) -> None:
        """No longer trust where these axes (default all) rest: they move, or may have."""
        if axes is None:
            self._rest_counts.clear()
            self._targets_in_flight.clear()
            return
        for axis in axes:
            self._rest_counts.pop(axis, None)
            self._targets_in_flight.pop(axis, None)

    # -- wire ------------------------------------------------------------------------

    def _node(self, axis: str) -> int:
        try:
            return self.nodes[axis]
        except KeyError:
            raise ValueError(f"{self.name}: no axis {axis!r} (axes {sorted(self.nodes)})") from None

    def _check_workspace(self, axis: str, um: float) -> None:
        box = self.workspace_um.get(axis)
        if box is not None and not box[0] <= um <= box[1]:
            raise SafetyLimitError(f"axis {axis} target {um:.1f} µm outside the workspace {box[0]:g}..{box[1]:g} µm",
                                   port=self.name)

    def _request(self, nodes: tuple[int, ...], command: str, argument: int | None) -> bytes:
        request = mvp.encode_request(nodes, command, argument, terminator=self.terminator)
        stale = self.transport.discard_input()
        if stale:
            log.warning("%s: discarded %r before %r", self.name, stale, request)
        self.transport.write(request)
        if self.echo:
            echo = self.transport.read_exact(len(request))
            if echo != request:
                raise ProtocolError(f"echo {echo!r} does not match the request {request!r}", port=self.name,
                                    last_exchange=self.transport.last_exchange)
        return request

    def _read_line(self) -> bytes:
        """The next reply line, skipping the leading terminator (and any blank line)."""
        for _ in range(3):
            line = self.transport.read_until(b"\n")
            if line.strip(b"\r\n"):
                return line
        raise ProtocolError("only blank lines where a reply was due", port=self.name,
                            last_exchange=self.transport.last_exchange)

    def _command(self, nodes: tuple[int, ...], command: str, argument: int | None = None, *, retry: bool,
                 acknowledged: bool | None = None) -> None:
        """A set command (silent, or `ok` per node with acknowledgements)."""
        if command == "sp" and argument is not None and argument > self.max_speed_sp:
            raise SafetyLimitError(f"speed SP {argument} above the ceiling {self.max_speed_sp}", port=self.name)
        acks = self.acknowledgements if acknowledged is None else acknowledged
        policy = self.retry if retry else NO_RETRY
        request = mvp.encode_request(nodes, command, argument, terminator=self.terminator)   # for the retry log
        with self.transport.lock:
            for attempt in range(1, policy.attempts + 1):
                try:
                    self._request(nodes, command, argument)
                    if acks:
                        for _ in (self.nodes.values() if mvp.BROADCAST in nodes else nodes):
                            reply = mvp.parse_reply(self._read_line())
                            if not isinstance(reply, mvp.Ack):
                                raise ProtocolError(f"expected ok, got {reply}", port=self.name,
                                                    last_exchange=self.transport.last_exchange)
                    return
                except (ProtocolError, DeviceTimeout, mvp.MVPCodecError) as exc:
                    if attempt < policy.attempts:
                        note_retry(self.transport, policy, attempt, request, exc)
                        continue
                    if not retry:
                        raise ProtocolError(f"{command!r} to node(s) {nodes} not confirmed ({exc}); not resent",
                                            port=self.name, last_exchange=self.transport.last_exchange) from exc
                    if isinstance(exc, DeviceError):
                        raise
                    raise ProtocolError(str(exc), port=self.name, last_exchange=self.transport.last_exchange) from exc

    def _query(self, node: int, command: str) -> int:
        """A query's value (signed), retried once after a garbled or missing reply."""
        digits = mvp.value_digits(command)
        policy = self.retry
        request = mvp.encode_request((node,), command, None, terminator=self.terminator)   # for the retry log
        with self.transport.lock:
            for attempt in range(1, policy.attempts + 1):
                try:
                    self._request((node,), command, None)
                    reply = mvp.parse_reply(self._read_line(), digits)
                    if not isinstance(reply, mvp.Reply) or reply.node != node:
                        raise ProtocolError(f"reply {reply} is not node {node}'s answer to {command!r}",
                                            port=self.name, last_exchange=self.transport.last_exchange)
                    return reply.value
                except (ProtocolError, DeviceTimeout, mvp.MVPCodecError) as exc:
                    if attempt < policy.attempts:
                        note_retry(self.transport, policy, attempt, request, exc)
                        continue
                    if isinstance(exc, DeviceError):
                        raise
                    raise ProtocolError(str(exc), port=self.name, last_exchange=self.transport.last_exchange) from exc
        raise AssertionError("unreachable")


"""Siskiyou MC-2000 controller, emulated: four MicroMo MVP 2001 servo nodes behind one serial port.

Nodes 1-4 are the MX7600's axes: 1 = T (the diagonal approach axis), 2 = X, 3 = Y,
4 = Z (design/protocols.md §2.1). Positions are encoder counts (198 472 per mm by
default). Motion is a trapezoidal profile evaluated lazily on the clock, so the
position and status bits at any `clock.now()` are exact and deterministic.

Speed units [INFERRED from the manual's "with a 500-count-per-revolution encoder and
500 µs sampling, 1 unit = 1 rpm"]: one SP (or V) unit is one rpm of a 500-line
quadrature encoder, 2000/60 counts/s at SR = 500 µs (scaled by 500/SR); one AC/DC unit
is one SP unit gained per sample period. So `SP 1000` is 33 333 counts/s (168 µm/s) and
`AC 25` reaches it in 20 ms. Both scales are constructor options.

Switches [INFERRED where the manual is silent, see §2.2 and §2.5]: `echo` (the
controller repeats each request line before anything else), `leading_terminator`
(each reply is preceded by CRLF), `banner` (`MVP2001 READY` at power-up and after
`RN`; off by default, its framing is unknown), `range_limits_counts` (the software
travel limits `LL -` / `LL` each node holds at power-up and after `RN`, as the bench's
engineer programmed them; the encoder's full range by default), `baud` (the DIP
switches' rate, which the pty checks only when its server is told to). Unknown or malformed commands are
ignored silently, as the protocol documents no error syntax. The loaded target (`LA`;
`LR` adds to it) changes only by `LA`, `LR`, `HO` and `RN`: a move stopped short
(abort, limit, fault) leaves it, so `M` resumes towards it.

Faults (`self.faults`, a pty_port.FaultPlan):
- `stall_moves`: a move starts (move-in-progress set) but the axis never moves and the
  move never completes, until `AB`, `DI` or `RN`.
- `error_replies`: the MVP 2001 has no error reply, so a "device error" here is the
  node tripping: each of the next N motion starts (`M`, non-zero `V`) runs for
  `trip_after_s`, then the node latches a following error (bit 7) and disables its
  drive (bit 8). It stops where it is, the command stays silent, and `EN` is refused
  until an `AB` clears the latch (the EPICS driver's "send AB before EN" note).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocols import mvp2001
from protocols.mvp2001 import Status

from .clock import Scheduler
from .pty_port import LineFirmware

COUNTS_PER_MM = 198472
ENCODER_MAX = 4_200_000
NODE_AXES = {1: "t", 2: "x", 3: "y", 4: "z"}
_GENERIC = {"LP", "LS", "HA", "HP", "HF", "SA", "AA", "AD", "POR", "I", "DER", "FD", "ANM", "O"}


@dataclass
class _Segment:
    """Constant acceleration from (t0, p0, v0) for t in [t0, t1]."""

    t0: float
    p0: float
    v0: float
    a: float
    t1: float

    def at(self, t: float) -> tuple[float, float]:
        tau = min(max(t, self.t0), self.t1) - self.t0
        return self.p0 + self.v0 * tau + 0.5 * self.a * tau * tau, self.v0 + self.a * tau


@dataclass
class _Motion:
    """A planned trajectory; `end_t` None means it never ends (velocity mode, stall)."""

    segments: list[_Segment]
    end_t: float | None
    end_p: float
    end_flags: Status = Status(0)
    end_disable: bool = False
    end_in_position: bool = True
    velocity_mode: bool = False


@dataclass
class _Node:
    number: int
    phys: float = 0.0
    zero: float = 0.0  # reported counts = phys - zero
    enabled: bool = False
    in_position: bool = True
    velocity_mode: bool = False
    latched: Status = Status(0)
    target: int = 0
    sp: int = 1000
    ac: int = 25
    dc: int = 25
    sr: int = 500
    ok: int = 0
    sd: int = 0
    ll_pos: int = ENCODER_MAX
    ll_neg: int = -ENCODER_MAX
    following_error: int = 0
    motion: _Motion | None = None
    generic: dict[str, int] = field(default_factory=dict)


def _plan_move(t: float, p0: float, v0: float, target: float, vmax: float, acc: float, dec: float) -> list[_Segment]:
    """Trapezoidal (or triangular) profile from (p0, v0) to rest at `target`."""
    segs: list[_Segment] = []
    d = target - p0
    if v0 != 0 and (math.copysign(1, v0) != math.copysign(1, d) or d == 0 or v0 * v0 / (2 * dec) > abs(d)):
        # Brake to rest first: moving away from the target or unable to stop before it.
        dur = abs(v0) / dec
        a = -math.copysign(dec, v0)
        seg = _Segment(t, p0, v0, a, t + dur)
        segs.append(seg)
        p0, _ = seg.at(seg.t1)
        v0, t = 0.0, seg.t1
        d = target - p0
    if d == 0:
        return segs
    s = math.copysign(1.0, d)
    dist, u = abs(d), abs(v0)
    vcap = max(vmax, u)
    vp = math.sqrt(max(0.0, (dist + u * u / (2 * acc)) / (1 / (2 * acc) + 1 / (2 * dec))))
    vp = max(min(vcap, vp), u)
    d1 = (vp * vp - u * u) / (2 * acc)
    d3 = vp * vp / (2 * dec)
    d2 = max(0.0, dist - d1 - d3)
    t1 = (vp - u) / acc
    t2 = d2 / vp if vp > 0 else 0.0
    t3 = vp / dec
    p = p0
    for dur, v_start, a in ((t1, u, acc), (t2, vp, 0.0), (t3, vp, -dec)):
        if dur <= 0:
            continue
        seg = _Segment(t, p, s * v_start, s * a, t + dur)
        segs.append(seg)
        p, _ = seg.at(seg.t1)
        t = seg.t1
    return segs


def _plan_velocity(t: float, p0: float, v0: float, v: float, acc: float, dec: float) -> list[_Segment]:
    """Ramp from v0 to v (AC when speeding up, DC when slowing down), then hold v forever."""
    segs: list[_Segment] = []
    if v != v0:
        rate = acc if abs(v) > abs(v0) and v * v0 >= 0 else dec
        dur = abs(v - v0) / rate
        seg = _Segment(t, p0, v0, math.copysign(rate, v - v0), t + dur)
        segs.append(seg)
        p0, _ = seg.at(seg.t1)
        t = seg.t1
    if v != 0:
        segs.append(_Segment(t, p0, v, 0.0, math.inf))
    return segs


def _crossing(seg: _Segment, level: float, sign: int) -> float | None:
    """First time within the segment at which the position passes `level` going outward
    (`sign` +1: upwards through an upper limit, -1: downwards through a lower one), or None.
    Arriving at the level and stopping there is not a crossing."""
    a, b, c = 0.5 * seg.a, seg.v0, seg.p0 - level
    roots: list[float] = []
    if a == 0:
        if b != 0:
            roots.append(-c / b)
    else:
        disc = b * b - 4 * a * c
        if disc >= 0:
            sq = math.sqrt(disc)
            roots += [(-b - sq) / (2 * a), (-b + sq) / (2 * a)]
    dur = seg.t1 - seg.t0
    for r in sorted(roots):
        if not 1e-12 < r <= dur:
            continue
        v = seg.v0 + seg.a * r
        if v * sign > 0 or (v == 0 and seg.a * sign > 0 and r < dur):
            return seg.t0 + r
    return None


class MC2000Firmware(LineFirmware):
    """One MC-2000 controller: MVP 2001 nodes 1-4 on one port (the rig has two, each on its own port)."""

    max_line = 128

    def __init__(
        self,
        clock: Scheduler,
        *,
        nodes: tuple[int, ...] = (1, 2, 3, 4),
        counts_per_mm: float = COUNTS_PER_MM,
        echo: bool = True,
        leading_terminator: bool = True,
        banner: bool = False,
        sp_unit_counts_s: float = 2000.0 / 60.0,
        ac_scale: float = 1.0,
        initial_counts: dict[int, int] | None = None,
        hard_limits_counts: tuple[float, float] | None = None,
        trip_after_s: float = 0.05,
        analog_input_bit: bool = True,
        baud: int = 38400,
        range_limits_counts: tuple[int, int] | None = None,
    ) -> None:
        super().__init__(clock)
        if not nodes or any(not 1 <= n <= mvp2001.MAX_NODE for n in nodes):
            raise ValueError(f"MC2000Firmware: nodes must be 1..{mvp2001.MAX_NODE}, got {nodes}")
        if counts_per_mm <= 0 or sp_unit_counts_s <= 0 or ac_scale <= 0:
            raise ValueError("MC2000Firmware: counts_per_mm, sp_unit_counts_s and ac_scale must be > 0")
        self.counts_per_mm = float(counts_per_mm)
        self.echo = echo
        self.leading_terminator = leading_terminator
        self.banner = banner
        self.sp_unit_counts_s = float(sp_unit_counts_s)
        self.ac_scale = float(ac_scale)
        self.hard_limits_counts = hard_limits_counts
        self.trip_after_s = float(trip_after_s)
        self.analog_input_bit = analog_input_bit
        self.baud = int(baud)  # DIP switches 3/4 (manual p.16); the wire checks it only if told to
        # the software travel limits (LL -, LL) each node holds at power-up and after RN:
        # what the bench's engineer programmed (None: the encoder's full range)
        if range_limits_counts is not None and not range_limits_counts[0] < range_limits_counts[1]:
            raise ValueError(f"MC2000Firmware: range_limits_counts must be (low, high), got {range_limits_counts}")
        self.range_limits_counts = range_limits_counts
        initial = initial_counts or {}
        unknown = sorted(set(initial) - set(nodes))
        if unknown:
            raise ValueError(f"MC2000Firmware: initial_counts for absent node(s) {unknown}")
        self.nodes: dict[int, _Node] = {}
        for n in nodes:
            c = float(initial.get(n, 0))
            self.nodes[n] = self._limited(_Node(number=n, phys=c, zero=0.0, target=int(round(c))))
        self._cr_pending = False
        self._resting_um: dict[int, float] | None = None

    def _limited(self, nd: _Node) -> _Node:
        """A node at power-up: with the programmed travel limits, if any."""
        if self.range_limits_counts is not None:
            nd.ll_neg, nd.ll_pos = (int(v) for v in self.range_limits_counts)
        return nd

    # -- the simulated bench reads these ----------------------------------------

    @property
    def counts_per_um(self) -> float:
        return self.counts_per_mm / 1000.0

    def position_um(self, node: int) -> float:
        """The axis's physical position (µm from where its encoder read 0 at power-up), at clock.now().
        Unaffected by `HO`/`RN`, which only move the encoder's zero."""
        with self.lock:
            return self._phys(self._node(node)) / self.counts_per_um

    def positions_um(self) -> dict[int, float]:
        """Every node's physical position (µm) at clock.now(); the simulated bench reads it every substep."""
        with self.lock:
            cached = self._resting_um
            if cached is not None:  # no node moves and no command came since: nothing changed
                return dict(cached)
            cpu = self.counts_per_um
            out = {n: self._phys(nd) / cpu for n, nd in self.nodes.items()}
            if all(nd.motion is None for nd in self.nodes.values()):
                self._resting_um = out
                return dict(out)
            return out

    def is_moving(self, node: int) -> bool:
        with self.lock:
            nd = self._node(node)
            self._settle(nd)
            return nd.motion is not None

    def status(self, node: int) -> Status:
        with self.lock:
            return self._status(self._node(node))

    def _node(self, node: int) -> _Node:
        try:
            return self.nodes[node]
        except KeyError:
            raise KeyError(f"MC2000Firmware has no node {node} (nodes {sorted(self.nodes)})") from None

    # -- wire ----------------------------------------------------------------------

    def attach(self, send) -> None:  # type: ignore[no-untyped-def]
        super().attach(send)
        if self.banner:
            self._send_line(mvp2001.BANNER)

    def receive(self, data: bytes) -> None:
        """Split lines at CR, LF or CRLF; echo each line with its own terminator, then handle it."""
        i, n = 0, len(data)
        while i < n:
            byte = data[i]
            if byte == 0x0A and self._cr_pending and not self._buffer:
                # the LF of a CRLF whose CR arrived in an earlier chunk
                self._cr_pending = False
                if self.echo:
                    self.send(b"\n")
                i += 1
                continue
            if byte in (0x0D, 0x0A):
                term = bytes([byte])
                if byte == 0x0D and i + 1 < n and data[i + 1] == 0x0A:
                    term = mvp2001.CRLF
                    i += 1
                self._cr_pending = term == mvp2001.CR
                line = bytes(self._buffer)
                self._buffer.clear()
                if self.echo:
                    self.send(line + term)
                self.handle_line(line)
            else:
                self._cr_pending = False
                if len(self._buffer) < self.max_line:
                    self._buffer.append(byte)
            i += 1

    def handle_line(self, line: bytes) -> None:
        self._resting_um = None  # a command may start, stop or re-zero motion
        try:
            request = mvp2001.parse_request(line)
        except mvp2001.MVPCodecError:
            return  # no error syntax: malformed lines are ignored
        targets = list(self.nodes) if mvp2001.BROADCAST in request.nodes else \
            [n for n in request.nodes if n in self.nodes]
        for n in targets:
            self._execute(self.nodes[n], request)

    def _send_line(self, body: bytes, delay_s: float = 0.0) -> None:
        data = mvp2001.frame_reply(body, leading_terminator=self.leading_terminator)
        if delay_s > 0:
            self.schedule(delay_s, lambda: self.send(data))
        else:
            self.send(data)

    def _reply(self, nd: _Node, value: int, command: str) -> None:
        digits = mvp2001.value_digits(command)
        bits = digits * 4
        value = max(-(1 << (bits - 1)), min((1 << bits) - 1, int(value)))
        self._send_line(mvp2001.encode_reply(nd.number, value, digits), nd.sd * 500e-6)

    def _ack(self, nd: _Node) -> None:
        if nd.ok:
            self._send_line(mvp2001.ACK, nd.sd * 500e-6)

    # -- motion ----------------------------------------------------------------------

    def _settle(self, nd: _Node) -> None:
        """Finish a motion whose end time has passed."""
        m = nd.motion
        if m is None or m.end_t is None or self.clock.now() < m.end_t:
            return
        nd.phys = m.end_p
        nd.latched |= m.end_flags
        if m.end_disable:
            nd.enabled = False
        nd.in_position = m.end_in_position
        nd.velocity_mode = False
        nd.motion = None

    def _state(self, nd: _Node) -> tuple[float, float]:
        """(physical position, velocity) at clock.now()."""
        if nd.motion is None:
            return nd.phys, 0.0
        self._settle(nd)
        m = nd.motion
        if m is None:
            return nd.phys, 0.0
        now = self.clock.now()
        if not m.segments:
            return nd.phys, 0.0
        for seg in m.segments:
            if now <= seg.t1:
                return seg.at(now)
        return m.segments[-1].at(m.segments[-1].t1)

    def _phys(self, nd: _Node) -> float:
        return self._state(nd)[0]

    def _freeze(self, nd: _Node) -> None:
        """Stop dead where the axis is now."""
        nd.phys = self._phys(nd)
        nd.motion = None
        nd.velocity_mode = False

    def _speed(self, nd: _Node, units: float) -> float:
        return units * self.sp_unit_counts_s * 500.0 / max(nd.sr, 1)

    def _accel(self, nd: _Node, units: float) -> float:
        return max(units, 1) * self._speed(nd, 1.0) / (max(nd.sr, 1) * 1e-6) * self.ac_scale

    def _limits(self, nd: _Node) -> list[tuple[float, Status, int]]:
        """(physical level, flag, direction) of every limit that stops motion."""
        out = [(nd.ll_pos + nd.zero, Status.RANGE_LIMIT, +1), (nd.ll_neg + nd.zero, Status.RANGE_LIMIT, -1)]
        if self.hard_limits_counts is not None:
            lo, hi = self.hard_limits_counts
            out += [(float(hi), Status.POSITIVE_LIMIT, +1), (float(lo), Status.NEGATIVE_LIMIT, -1)]
        return out

    def _start(self, nd: _Node, segments: list[_Segment], p_end: float, direction: int,
               velocity_mode: bool) -> None:
        now = self.clock.now()
        p0, _ = self._state(nd)
        nd.latched &= ~(Status.RANGE_LIMIT | Status.POSITIVE_LIMIT | Status.NEGATIVE_LIMIT)
        nd.in_position = False
        nd.velocity_mode = velocity_mode
        # Already at or beyond a limit and heading further: the move does not start.
        for level, flag, sign in self._limits(nd):
            if direction == sign and (p0 - level) * sign >= 0:
                nd.phys = p0
                nd.motion = None
                nd.velocity_mode = False
                nd.latched |= flag
                nd.in_position = True
                return
        end_t: float | None = segments[-1].t1 if segments else now
        if end_t == math.inf:
            end_t = None
        motion = _Motion(segments, end_t, p_end, velocity_mode=velocity_mode)
        # The first limit crossed stops the axis there.
        first: tuple[float, float, Status] | None = None
        for seg in segments:
            for level, flag, sign in self._limits(nd):
                t_cross = _crossing(seg, level, sign)
                if t_cross is not None and (first is None or t_cross < first[0]):
                    first = (t_cross, level, flag)
            if first is not None:
                break
        if first is not None:
            t_cross, level, flag = first
            motion.segments = [s for s in segments if s.t0 < t_cross]
            motion.segments[-1] = _Segment(motion.segments[-1].t0, motion.segments[-1].p0,
                                           motion.segments[-1].v0, motion.segments[-1].a, t_cross)
            motion.end_t, motion.end_p, motion.end_flags = t_cross, level, flag
        if self.faults.take_error():
            t_trip = now + self.trip_after_s
            if motion.end_t is None or t_trip < motion.end_t:
                kept = [s for s in motion.segments if s.t0 < t_trip]
                if kept:
                    last = kept[-1]
                    kept[-1] = _Segment(last.t0, last.p0, last.v0, last.a, min(last.t1, t_trip))
                    p_trip, _ = kept[-1].at(t_trip)
                else:
                    p_trip = p0
                motion.segments = kept
                motion.end_t, motion.end_p = t_trip, p_trip
                motion.end_flags = Status.FOLLOWING_ERROR
                motion.end_disable = True
                motion.end_in_position = False
                nd.following_error = 0x7FFF
        if self.faults.stall_moves:
            motion = _Motion([], None, p0, velocity_mode=velocity_mode)
        nd.phys = p0
        nd.motion = motion
        self._settle(nd)

    def _move(self, nd: _Node) -> None:
        if not nd.enabled:
            return
        p0, v0 = self._state(nd)
        target = nd.target + nd.zero
        segs = _plan_move(self.clock.now(), p0, v0, target, self._speed(nd, nd.sp),
                          self._accel(nd, nd.ac), self._accel(nd, nd.dc))
        direction = 0 if target == p0 else (1 if target > p0 else -1)
        self._start(nd, segs, target, direction, velocity_mode=False)

    def _velocity(self, nd: _Node, v_units: int) -> None:
        if not nd.enabled:
            return
        p0, v0 = self._state(nd)
        v = self._speed(nd, v_units)
        if v == 0 and nd.motion is None:
            return
        segs = _plan_velocity(self.clock.now(), p0, v0, v, self._accel(nd, nd.ac), self._accel(nd, nd.dc))
        p_end = segs[-1].at(segs[-1].t1)[0] if segs and segs[-1].t1 != math.inf else p0
        direction = 0 if v == 0 else (1 if v > 0 else -1)
        self._start(nd, segs, p_end, direction, velocity_mode=v != 0)

    def _abort(self, nd: _Node) -> None:
        nd.latched &= ~Status.FOLLOWING_ERROR
        nd.following_error = 0
        self._settle(nd)
        if nd.motion is None:
            return
        if not nd.motion.segments:  # stalled: it never moved
            self._freeze(nd)
            nd.in_position = True
            return
        p0, v0 = self._state(nd)
        dec = self._accel(nd, nd.dc)
        dur = abs(v0) / dec
        seg = _Segment(self.clock.now(), p0, v0, -math.copysign(dec, v0) if v0 else 0.0, self.clock.now() + dur)
        nd.phys = p0
        nd.motion = _Motion([seg] if dur > 0 else [], self.clock.now() + dur, seg.at(seg.t1)[0])
        nd.velocity_mode = False
        self._settle(nd)

    def _status(self, nd: _Node) -> Status:
        self._settle(nd)
        flags = Status(0)
        if self.analog_input_bit:
            flags |= Status.ANALOG_INPUT
        if not nd.enabled:
            flags |= Status.DRIVE_DISABLED
        if nd.motion is not None:
            flags |= Status.MOVE_IN_PROGRESS
            if nd.motion.velocity_mode:
                flags |= Status.VELOCITY_MODE
        elif nd.in_position:
            flags |= Status.IN_POSITION
        return flags | nd.latched

    def _reset(self, nd: _Node) -> None:
        phys = self._phys(nd)
        fresh = self._limited(_Node(number=nd.number, phys=phys, zero=phys, target=0))
        self.nodes[nd.number] = fresh
        if self.banner:
            self._send_line(mvp2001.BANNER)

    # -- commands ----------------------------------------------------------------------

    def _execute(self, nd: _Node, req: mvp2001.Request) -> None:
        cmd, arg = req.command, req.argument
        value: int | None = None
        if arg is not None and cmd != "LL":
            try:
                value = req.int_argument()
            except mvp2001.MVPCodecError:
                return
        if cmd == "POS":
            self._reply(nd, int(round(self._phys(nd) - nd.zero)), cmd)
        elif cmd == "ST":
            self._reply(nd, int(self._status(nd)), cmd)
        elif cmd == "ERR":
            self._reply(nd, nd.following_error, cmd)
        elif cmd in ("SP", "AC", "DC", "SR", "OK", "SD"):
            attr = cmd.lower()
            if value is None:
                self._reply(nd, getattr(nd, attr), cmd)
                return
            bounds = {"SP": (0, 65535), "AC": (1, 65535), "DC": (1, 65535), "SR": (100, 10000),
                      "OK": (0, 1), "SD": (0, 255)}[cmd]
            if bounds[0] <= value <= bounds[1]:
                setattr(nd, attr, value)
                self._ack(nd)
        elif cmd in ("LA", "LR"):
            if value is None:
                self._reply(nd, nd.target, cmd)
                return
            target = value if cmd == "LA" else nd.target + value
            if abs(target) <= 2**31 - 1:
                nd.target = target
                self._ack(nd)
        elif cmd == "M":
            self._ack(nd)
            self._move(nd)
        elif cmd == "V":
            if value is None:
                _, v = self._state(nd)
                self._reply(nd, int(round(v / self._speed(nd, 1.0))), cmd)
                return
            if abs(value) <= 65535:
                self._ack(nd)
                self._velocity(nd, value)
        elif cmd == "AB":
            self._ack(nd)
            self._abort(nd)
        elif cmd == "EN":
            self._settle(nd)
            if not nd.latched & Status.FOLLOWING_ERROR:
                nd.enabled = True
                self._ack(nd)
        elif cmd == "DI":
            self._settle(nd)
            if nd.motion is not None:
                self._freeze(nd)
                nd.in_position = True
            nd.enabled = False
            self._ack(nd)
        elif cmd == "HO":
            phys, _ = self._state(nd)
            new = 0 if value is None else value
            shift = (phys - nd.zero) - new
            nd.zero += shift
            nd.target = int(round(nd.target - shift))
            self._ack(nd)
        elif cmd == "RN":
            self._reset(nd)
        elif cmd == "LL":
            self._limit_command(nd, arg)
        elif cmd in _GENERIC:
            if value is None:
                self._reply(nd, nd.generic.get(cmd, 0), cmd)
            else:
                nd.generic[cmd] = value
                self._ack(nd)
        # anything else: silent [INFERRED]

    def _limit_command(self, nd: _Node, arg: str | None) -> None:
        if arg is None:
            self._reply(nd, nd.ll_pos, "LL")
        elif arg == "-":
            self._reply(nd, nd.ll_neg, "LL")
        else:
            try:
                value = int(arg)
            except ValueError:
                return
            if abs(value) > 2**31 - 1:
                return
            if arg.startswith("-"):
                nd.ll_neg = value
            else:
                nd.ll_pos = value
            self._ack(nd)

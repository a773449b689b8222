"""Emulated Prior ProScan III controller with an H117 XY stage, on the simulated clock.

Speaks the standard-mode command language of protocols/prior.py (design/protocols.md
§1). The stage position is kept in microsteps, in the stage's physical frame (origin
at power-on), and shown to the client in user units (`RES,s` µm) relative to an origin
the client may redefine (`PS`, `Z`, `SIS`). Moves follow a trapezoidal speed profile
along a straight line, computed on demand from the clock, so `P`/`PS`/`$` answered
during a move show the interpolated state; the move's `R` is an event due at the end
of the move, fired when the clock passes it.

A focus drive (the Z axis) is fitted by default (`ProScanOptions.focus_fitted`): a real
H117 bench normally has a Prior focus drive on the microscope, on the same controller.
It keeps its own position (microsteps, user unit `RES,z` µm, 0.1 µm by default), runs
its own trapezoidal moves (`U,n` up, `D,n` down, `V,z` absolute; each `R` at the end of
its move, `$` bit D02 while it moves) alongside the XY stage's, and is read by `PZ` and
as the third field of `P`. With `focus_fitted=False` the controller answers as one
without a focus drive: `FOCUS = NONE`, `P` → `x,y,0`, Z commands → `E,7` (NO FOCUS).

Points the public sources leave open are options ([INFERRED] or [3RD-PARTY] in
`ProScanOptions`); the defaults follow protocols.md's recommendations.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from protocols import prior as P

from .clock import Scheduler
from .pty_port import LineFirmware


@dataclass
class ProScanOptions:
    """How the emulated controller and stage behave (µm, s)."""

    resolution_um: float = 1.0  # [3RD-PARTY] default user unit on the stage
    microsteps_per_micron: int = 25  # [INFERRED] H117 with a 2 mm screw (250 µsteps × 200 / 2000 µm)
    # [INFERRED] H117 travel (no public source): 114 × 75 mm, power-on position at mid-travel.
    x_limits_um: tuple[float, float] = (-57000.0, 57000.0)
    y_limits_um: tuple[float, float] = (-37500.0, 37500.0)
    start_position_um: tuple[float, float] = (0.0, 0.0)
    # [INFERRED] speed model: SMS/SAS are percent of these (linear).
    full_speed_um_s: float = 5000.0
    full_acceleration_um_s2: float = 25000.0
    max_speed_percent: int = 1000  # [3RD-PARTY] manual v1.16: 1–1000 ("higher values allowed")
    initial_sms: int = 100  # a real H117 answers SMS → 100 (MEBP notes)
    initial_sas: int = 100
    initial_scs: int = 100  # stored only: the profile is trapezoidal, no S-curve [INFERRED]
    # Z S-curve (`SCZ`), stored only; a real firmware 1.03 answers 100 ([3RD-PARTY] sweepme
    # docs/command-map.md, "Confirmed against hardware"; manual v1.16 §4.4 lists `SCZ` / `SCZ,c`).
    initial_scz: int = 100
    # The focus step `C` / `C,w` of the bare `U` / `D` (manual v1.16 §4.4: "U: move up by one
    # step of C", via sweepme's command map); firmware 1.03 answers `C` → 1000 [3RD-PARTY].
    # [INFERRED] w is in the focus's user units (RES,z), as U,n / D,n are.
    initial_focus_step: int = 1000
    # [CERTAIN] manual: R at the end of the move. False: R at once, as NikonTiCtrl assumes.
    r_at_end_of_move: bool = True
    # [3RD-PARTY open question] a move aborted by K/I also sends its own R.
    extra_r_after_stop: bool = False
    # [INFERRED] I answers R once the deceleration ends (True) or at once (False).
    r_after_controlled_stop: bool = False
    queue_capacity: int = 100  # waiting moves besides the running one (sweepme's reading)
    # [INFERRED] VS units: "um" (µm/s, as QInstrument documents) or "user" (user units/s).
    velocity_units: str = "um"
    compatibility_mode: int = 0  # COMP: 0 standard; 1 = legacy, no move queue (E,19) [INFERRED]
    fault_error_code: int = 4  # the E,n sent while FaultPlan.error_replies lasts [INFERRED]
    version: str = "103"
    date_lines: tuple[str, str] = ("Prior Scientific Instruments ProScan H31XYZEF controller",
                                   "Version 1.03 compiled Feb 16 2016 13:43:31")
    serial_number: str = "1216304"
    stage_name: str = "H117P1N4/F"
    stage_type: int = 25
    joystick_fitted: bool = True
    step_size: tuple[int, int] = (1000, 1000)  # X: L/R/F/B step, user units (firmware 1.03)
    backlash: tuple[int, int] = (1, 125)  # BLSH on real hardware; stored, not modelled
    baud: int = 9600
    # Commands answered E,5 as on other models/firmware (e.g. ("SCS",) for an OptiScan II).
    unsupported_commands: tuple[str, ...] = ()
    # --- focus drive (Z). Fitted on the emulated bench by default (a real H117 bench has one).
    focus_fitted: bool = True
    focus_name: str = "PS3H122R"  # a Prior stepper focus drive; [INFERRED] the FOCUS line's text
    focus_resolution_um: float = 0.1  # [3RD-PARTY] default user unit on the focus axis
    focus_microsteps_per_micron: int = 250  # [INFERRED] (no public source for the H122 scaling)
    # [INFERRED] focus travel from the power-on position (the objective's room: no public source)
    focus_limits_um: tuple[float, float] = (-5000.0, 5000.0)
    focus_start_um: float = 0.0
    # [INFERRED] SMZ/SAZ are percent of these (linear), as for the stage
    focus_full_speed_um_s: float = 300.0
    focus_full_acceleration_um_s2: float = 3000.0
    # [INFERRED] U ("up") raises the focal plane and counts PZ up; False: U counts PZ down.
    focus_up_is_plus: bool = True
    # [INFERRED] a focus move runs alongside an XY move (True) instead of waiting behind it.
    focus_concurrent: bool = True

    def __post_init__(self) -> None:
        def bad(what: str) -> ValueError:
            return ValueError(f"ProScanOptions: {what}")

        if not self.resolution_um > 0:
            raise bad(f"resolution_um must be > 0, got {self.resolution_um}")
        if self.microsteps_per_micron <= 0:
            raise bad(f"microsteps_per_micron must be > 0, got {self.microsteps_per_micron}")
        for name in ("x_limits_um", "y_limits_um"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise bad(f"{name} must be (low, high) with low < high, got {(lo, hi)}")
        for value, (lo, hi), axis in zip(self.start_position_um, (self.x_limits_um, self.y_limits_um), "xy"):
            if not lo <= value <= hi:
                raise bad(f"start_position_um {axis}={value} is outside the limits {(lo, hi)}")
        if not (self.full_speed_um_s > 0 and self.full_acceleration_um_s2 > 0):
            raise bad("full_speed_um_s and full_acceleration_um_s2 must be > 0")
        if self.velocity_units not in ("um", "user"):
            raise bad(f"velocity_units must be 'um' or 'user', got {self.velocity_units!r}")
        if self.queue_capacity < 0:
            raise bad(f"queue_capacity must be >= 0, got {self.queue_capacity}")
        if self.compatibility_mode not in (0, 1):
            raise bad(f"compatibility_mode must be 0 or 1, got {self.compatibility_mode}")
        if len(self.version) != 3 or not self.version.isdigit():
            raise bad(f"version must be three digits, got {self.version!r}")
        if not self.focus_resolution_um > 0 or self.focus_microsteps_per_micron <= 0:
            raise bad("focus_resolution_um and focus_microsteps_per_micron must be > 0")
        lo, hi = self.focus_limits_um
        if not lo <= self.focus_start_um <= hi or not lo < hi:
            raise bad(f"focus_start_um {self.focus_start_um} must lie in focus_limits_um {(lo, hi)}")
        if not (self.focus_full_speed_um_s > 0 and self.focus_full_acceleration_um_s2 > 0):
            raise bad("focus_full_speed_um_s and focus_full_acceleration_um_s2 must be > 0")


@dataclass
class _Motion:
    """One straight-line motion in physical microsteps, piecewise constant acceleration."""

    t0: float
    start: tuple[float, float]
    end: tuple[float, float]
    direction: tuple[float, float]
    phases: tuple[tuple[float, float, float], ...]  # (duration s, start speed µsteps/s, accel)
    axes: P.MotionBit
    kind: str = "move"  # move | home | velocity | stop
    owes_r: bool = True
    stalled: bool = False

    @property
    def duration(self) -> float:
        return sum(p[0] for p in self.phases)

    def distance_at(self, t: float) -> float:
        return _travelled(self.phases, min(max(t - self.t0, 0.0), self.duration))

    def speed_at(self, t: float) -> float:
        if self.stalled:
            return 0.0
        tau = min(max(t - self.t0, 0.0), self.duration)
        for d, v0, a in self.phases:
            if tau <= d:
                return max(0.0, v0 + a * tau)
            tau -= d
        return 0.0

    def position_at(self, t: float) -> tuple[float, float]:
        if self.stalled:
            return self.start
        if t >= self.t0 + self.duration:
            return self.end
        s = self.distance_at(t)
        return (self.start[0] + self.direction[0] * s, self.start[1] + self.direction[1] * s)


@dataclass
class _Queued:
    kind: str  # abs | rel | home
    x: float | None  # user units (abs: target; rel: offset); None = axis unchanged
    y: float | None


def _travelled(phases: tuple[tuple[float, float, float], ...], tau: float) -> float:
    """Distance covered `tau` seconds into a move of (duration, start speed, accel) phases."""
    s = 0.0
    for d, v0, a in phases:
        dt = min(tau, d)
        s += v0 * dt + 0.5 * a * dt * dt
        tau -= dt
        if tau <= 0:
            break
    return s


def _trapezoid(distance: float, speed: float, accel: float) -> tuple[tuple[float, float, float], ...]:
    """Phases of a rest-to-rest move over `distance` with speed and acceleration limits."""
    if distance <= 0:
        return ()
    if distance <= speed * speed / accel:
        t1 = math.sqrt(distance / accel)
        return ((t1, 0.0, accel), (t1, accel * t1, -accel))
    t_acc = speed / accel
    cruise = (distance - speed * t_acc) / speed
    return ((t_acc, 0.0, accel), (cruise, speed, 0.0), (t_acc, speed, -accel))


@dataclass
class _FocusMove:
    """One focus move in physical microsteps (rest to rest, trapezoidal)."""

    t0: float
    start: float
    end: float
    phases: tuple[tuple[float, float, float], ...]

    @property
    def duration(self) -> float:
        return sum(p[0] for p in self.phases)

    def position_at(self, t: float) -> float:
        s = _travelled(self.phases, min(max(t - self.t0, 0.0), self.duration))
        return self.start + math.copysign(s, self.end - self.start)


class ProScanFirmware(LineFirmware):
    """A ProScan III in standard mode driving an H117 stage and (optionally) a focus drive."""

    def __init__(self, clock: Scheduler, options: ProScanOptions | None = None) -> None:
        super().__init__(clock)
        self.options = options or ProScanOptions()
        o = self.options
        mpu = o.microsteps_per_micron
        self.resolution_um = o.resolution_um
        self.sms = o.initial_sms
        self.sas = o.initial_sas
        self.scs = o.initial_scs
        self.scz = o.initial_scz
        self.focus_step = o.initial_focus_step
        self.comp = o.compatibility_mode
        self.error_text_mode = False
        self.joystick_enabled = o.joystick_fitted
        self.step_size = tuple(o.step_size)
        self.backlash = tuple(o.backlash)
        self.baud = o.baud
        self.direction = [1, 1]  # XD, YD
        self.limit_latch = P.LimitBit(0)
        self._limits_ms = ((o.x_limits_um[0] * mpu, o.x_limits_um[1] * mpu),
                           (o.y_limits_um[0] * mpu, o.y_limits_um[1] * mpu))
        self._pos_ms = (o.start_position_um[0] * mpu, o.start_position_um[1] * mpu)
        self._origin_ms = [self._pos_ms[0], self._pos_ms[1]]
        self._motion: _Motion | None = None
        self._end_timer = None
        self._queue: deque[_Queued] = deque()
        fmpu = o.focus_microsteps_per_micron
        self.focus_resolution_um = o.focus_resolution_um
        self.smz = 100
        self.saz = 100
        self._focus_limits_ms = (o.focus_limits_um[0] * fmpu, o.focus_limits_um[1] * fmpu)
        self._focus_ms = o.focus_start_um * fmpu
        self._focus_origin_ms = self._focus_ms
        self._focus_move: _FocusMove | None = None
        self._focus_timer = None
        self._focus_queue: deque[tuple[str, float]] = deque()  # (abs | rel, user units)
        self.commands_handled = 0
        self._unsupported = {name.upper() for name in o.unsupported_commands}
        self._handlers: dict[str, Callable[[P.Command], None]] = {
            "": self._cmd_position, "P": self._cmd_p, "PS": self._cmd_ps, "PX": self._cmd_px,
            "PY": self._cmd_py, "G": self._cmd_g, "GR": self._cmd_gr, "GX": self._cmd_gx,
            "GY": self._cmd_gy, "M": self._cmd_m, "SIS": self._cmd_sis, "L": self._cmd_step,
            "R": self._cmd_step, "F": self._cmd_step, "B": self._cmd_step, "K": self._cmd_k,
            "I": self._cmd_i, "$": self._cmd_status, "Z": self._cmd_z, "RES": self._cmd_res,
            "SMS": self._cmd_sms, "SAS": self._cmd_sas, "SCS": self._cmd_scs, "X": self._cmd_x,
            "VS": self._cmd_vs, "H": self._cmd_h, "J": self._cmd_j, "=": self._cmd_latch,
            "LMT": self._cmd_lmt, "BLSH": self._cmd_blsh, "XD": self._cmd_dir, "YD": self._cmd_dir,
            "?": self._cmd_info, "STAGE": self._cmd_stage, "FOCUS": self._cmd_focus,
            "FILTER": self._cmd_filter, "VERSION": self._cmd_version, "DATE": self._cmd_date,
            "SERIAL": self._cmd_serial, "ERRORSTAT": self._cmd_errorstat, "ERROR": self._cmd_error,
            "BAUD": self._cmd_baud, "COMP": self._cmd_comp, "V": self._cmd_v,
            "U": self._cmd_u, "D": self._cmd_d, "PZ": self._cmd_pz, "SMZ": self._cmd_smz,
            "SAZ": self._cmd_saz, "SCZ": self._cmd_scz, "C": self._cmd_c,
        }

    # ------------------------------------------------------------ for the bench

    def position_um(self) -> tuple[float, float, float]:
        """The stage's and focus drive's true physical position (µm from power-on) at `clock.now()`.

        z is the focus drive's (0 when none is fitted): + raises the focal plane.
        """
        with self.lock:
            x, y = self._current_ms()
            mpu = self.options.microsteps_per_micron
            return (x / mpu, y / mpu, self._focus_now_ms() / self.options.focus_microsteps_per_micron)

    def focus_um(self) -> float:
        """The focus drive's true physical position (µm from power-on, + up) at `clock.now()`."""
        with self.lock:
            return self._focus_now_ms() / self.options.focus_microsteps_per_micron

    def is_moving(self) -> bool:
        """Any axis moving (XY or the focus drive)."""
        with self.lock:
            return self._motion is not None or self._focus_move is not None

    # ------------------------------------------------------------- the wire

    def handle_line(self, line: bytes) -> None:
        self.commands_handled += 1
        if self.faults.take_error():
            self._error(self.options.fault_error_code)
            return
        try:
            command = P.parse_command(line)
        except P.PriorParseError:
            self._error(P.ErrorCode.STRING_PARSE)
            return
        handler = self._handlers.get(command.name)
        if handler is None or command.name in self._unsupported:
            self._error(P.ErrorCode.COMMAND_NOT_FOUND)
            return
        try:
            handler(command)
        except P.PriorParseError:
            self._error(P.ErrorCode.STRING_PARSE)
        except _Refused as refused:
            self._error(refused.code)
        except (ValueError, ArithmeticError):  # e.g. an argument too large to be a float
            self._error(P.ErrorCode.VALUE_OUT_OF_RANGE)

    # ------------------------------------------------------------- replies

    def _error(self, code: int) -> None:
        self.send(P.encode_error(int(code), text_mode=self.error_text_mode))

    def _ack(self) -> None:
        self.send(P.encode_ack())

    # ------------------------------------------------------------- units

    @property
    def _ms_per_unit(self) -> float:
        return self.resolution_um * self.options.microsteps_per_micron

    def _current_ms(self) -> tuple[float, float]:
        if self._motion is not None:
            return self._motion.position_at(self.clock.now())
        return self._pos_ms

    def _to_user(self, axis: int, ms: float) -> int:
        return int(round(self.direction[axis] * (ms - self._origin_ms[axis]) / self._ms_per_unit))

    def _to_ms(self, axis: int, user: float) -> float:
        return self._origin_ms[axis] + self.direction[axis] * user * self._ms_per_unit

    def _user_position(self) -> tuple[int, int]:
        x, y = self._current_ms()
        return self._to_user(0, x), self._to_user(1, y)

    def _busy(self) -> bool:
        return self._motion is not None or bool(self._queue)

    def _status_bits(self) -> P.MotionBit:
        bits = self._motion.axes if self._motion is not None else P.MotionBit(0)
        if self._focus_move is not None:
            bits |= P.MotionBit.Z
        return bits

    # ------------------------------------------------------------- focus drive

    @property
    def _focus_ms_per_unit(self) -> float:
        return self.focus_resolution_um * self.options.focus_microsteps_per_micron

    def _focus_now_ms(self) -> float:
        if self._focus_move is not None:
            return self._focus_move.position_at(self.clock.now())
        return self._focus_ms

    def _focus_user(self) -> int:
        return int(round((self._focus_now_ms() - self._focus_origin_ms) / self._focus_ms_per_unit))

    def _need_focus(self) -> None:
        if not self.options.focus_fitted:
            raise _Refused(P.ErrorCode.NO_FOCUS)

    def _focus_enqueue(self, kind: str, user: float) -> None:
        """Queue a focus move (abs: target; rel: offset, user units, + = PZ up)."""
        self._need_focus()
        if self._focus_move is not None or self._focus_queue or (not self.options.focus_concurrent and self._busy()):
            if self.comp == 1:
                raise _Refused(P.ErrorCode.COMPATIBILITY_MODE_SET)
            if len(self._focus_queue) >= self.options.queue_capacity:
                raise _Refused(P.ErrorCode.QUEUE_FULL)
        if not self.options.r_at_end_of_move:
            self.send(P.encode_move_done())
        self._focus_queue.append((kind, user))
        if self._focus_move is None:
            self._focus_start_next()

    def _focus_start_next(self) -> None:
        if not self.options.focus_concurrent and self._busy():
            return  # waits behind the XY moves; _finish starts it
        while self._focus_move is None and self._focus_queue:
            kind, user = self._focus_queue.popleft()
            here = self._focus_ms
            if kind == "rel":
                end = here + user * self._focus_ms_per_unit
            else:
                end = self._focus_origin_ms + user * self._focus_ms_per_unit
            lo, hi = self._focus_limits_ms
            end = min(max(end, lo), hi)
            fmpu = self.options.focus_microsteps_per_micron
            speed = self.options.focus_full_speed_um_s * self.smz / 100.0 * fmpu
            accel = self.options.focus_full_acceleration_um_s2 * self.saz / 100.0 * fmpu
            move = _FocusMove(self.clock.now(), here, end, _trapezoid(abs(end - here), speed, accel))
            self._focus_move = move
            if move.duration <= 0:
                self._focus_finish()
                continue
            self._focus_timer = self.schedule(move.duration, self._focus_finish)

    def _focus_finish(self) -> None:
        move = self._focus_move
        if move is None:
            return
        self._focus_timer = None
        self._focus_ms = move.end
        self._focus_move = None
        lo, hi = self._focus_limits_ms
        if move.end <= lo and move.end < move.start:
            self.limit_latch |= P.LimitBit.MINUS_Z
        if move.end >= hi and move.end > move.start:
            self.limit_latch |= P.LimitBit.PLUS_Z
        if self.options.r_at_end_of_move:
            self.send(P.encode_move_done())
        self._focus_start_next()

    def _focus_stop(self) -> None:
        """K or I: the focus stops where it is (no deceleration modelled [INFERRED]), queue emptied."""
        self._focus_queue.clear()
        if self._focus_move is not None:
            if self._focus_timer is not None:
                self._focus_timer.cancel()
                self._focus_timer = None
            self._focus_ms = self._focus_move.position_at(self.clock.now())
            self._focus_move = None

    # ------------------------------------------------------------- motion

    def _clamp(self, axis: int, ms: float) -> float:
        lo, hi = self._limits_ms[axis]
        return min(max(ms, lo), hi)

    def _enqueue(self, item: _Queued) -> None:
        if self._motion is not None and self._motion.kind == "velocity":
            raise _Refused(P.ErrorCode.NOT_IDLE)  # [INFERRED] no queued moves under VS
        if self._busy():
            if self.comp == 1:
                raise _Refused(P.ErrorCode.COMPATIBILITY_MODE_SET)  # [INFERRED]
            if len(self._queue) >= self.options.queue_capacity:
                raise _Refused(P.ErrorCode.QUEUE_FULL)
        if not self.options.r_at_end_of_move:
            self.send(P.encode_move_done())
        self._queue.append(item)
        if self._motion is None:
            self._start_next()

    def _target_ms(self, item: _Queued, here: tuple[float, float]) -> tuple[float, float]:
        if item.kind == "home":
            return (self._limits_ms[0][0], self._limits_ms[1][0])
        target = []
        for axis, value in enumerate((item.x, item.y)):
            if value is None:
                target.append(here[axis])
            elif item.kind == "rel":
                target.append(here[axis] + self.direction[axis] * value * self._ms_per_unit)
            else:
                target.append(self._to_ms(axis, value))
        return (self._clamp(0, target[0]), self._clamp(1, target[1]))

    def _start_next(self) -> None:
        """Start queued moves until one takes time (zero-length moves complete at once)."""
        while self._motion is None and self._queue:
            item = self._queue.popleft()
            here = self._pos_ms
            end = self._target_ms(item, here)
            dx, dy = end[0] - here[0], end[1] - here[1]
            distance = math.hypot(dx, dy)
            mpu = self.options.microsteps_per_micron
            speed = self.options.full_speed_um_s * self.sms / 100.0 * mpu
            accel = self.options.full_acceleration_um_s2 * self.sas / 100.0 * mpu
            axes = P.MotionBit(0)
            if abs(dx) > 1e-9:
                axes |= P.MotionBit.X
            if abs(dy) > 1e-9:
                axes |= P.MotionBit.Y
            direction = (dx / distance, dy / distance) if distance > 0 else (0.0, 0.0)
            motion = _Motion(self.clock.now(), here, end, direction, _trapezoid(distance, speed, accel),
                             axes, kind="home" if item.kind == "home" else "move",
                             owes_r=self.options.r_at_end_of_move, stalled=self.faults.stall_moves)
            self._motion = motion
            if motion.stalled:
                if not axes:
                    motion.axes = P.MotionBit.X | P.MotionBit.Y
                return  # never ends; K or I clears it
            if motion.duration <= 0:
                self._finish()
                continue
            self._end_timer = self.schedule(motion.duration, self._finish)

    def _finish(self) -> None:
        """The end of the running motion: land exactly, latch limits, answer R, go on."""
        motion = self._motion
        if motion is None:
            return
        self._end_timer = None
        self._pos_ms = motion.end
        self._motion = None
        self._latch_limits(motion)
        if motion.kind == "home":
            self._origin_ms = [self._pos_ms[0], self._pos_ms[1]]
        if motion.owes_r:
            self.send(P.encode_move_done())
        self._start_next()
        if self._focus_queue and self._focus_move is None:
            self._focus_start_next()

    def _latch_limits(self, motion: _Motion) -> None:
        bits = (P.LimitBit.MINUS_X, P.LimitBit.PLUS_X), (P.LimitBit.MINUS_Y, P.LimitBit.PLUS_Y)
        for axis in (0, 1):
            lo, hi = self._limits_ms[axis]
            moving = motion.end[axis] - motion.start[axis]
            if motion.end[axis] <= lo and moving < 0:
                self.limit_latch |= bits[axis][0]
            if motion.end[axis] >= hi and moving > 0:
                self.limit_latch |= bits[axis][1]

    def _stop(self, controlled: bool) -> None:
        self._focus_stop()
        self._queue.clear()
        motion = self._motion
        if motion is not None:
            if self._end_timer is not None:
                self._end_timer.cancel()
                self._end_timer = None
            now = self.clock.now()
            here = motion.position_at(now)
            aborted_owes_r = motion.owes_r and motion.kind != "stop"
            speed = motion.speed_at(now)
            accel = self.options.full_acceleration_um_s2 * self.sas / 100.0 * self.options.microsteps_per_micron
            self._motion = None
            self._pos_ms = here
            if aborted_owes_r and self.options.extra_r_after_stop:
                self.send(P.encode_move_done())
            if controlled and speed > 0 and not motion.stalled:
                t = speed / accel
                s = speed * t / 2
                end = (self._clamp(0, here[0] + motion.direction[0] * s),
                       self._clamp(1, here[1] + motion.direction[1] * s))
                decel = _Motion(now, here, end, motion.direction, ((t, speed, -accel),), motion.axes,
                                kind="stop", owes_r=self.options.r_after_controlled_stop)
                self._motion = decel
                self._end_timer = self.schedule(t, self._finish)
                if decel.owes_r:
                    return
        self.send(P.encode_move_done())

    # ------------------------------------------------------------- commands: motion

    def _ints(self, command: P.Command, n_min: int, n_max: int) -> list[int]:
        if not n_min <= len(command.args) <= n_max:
            raise _Refused(P.ErrorCode.STRING_PARSE)
        return [P.parse_int_arg(command, i) for i in range(len(command.args))]

    def _cmd_g(self, c: P.Command) -> None:
        values = self._ints(c, 2, 3)  # a z value is accepted and ignored [INFERRED]: the driver moves Z by U/D
        self._enqueue(_Queued("abs", values[0], values[1]))

    def _cmd_gr(self, c: P.Command) -> None:
        values = self._ints(c, 2, 3)
        self._enqueue(_Queued("rel", values[0], values[1]))

    def _cmd_gx(self, c: P.Command) -> None:
        self._enqueue(_Queued("abs", self._ints(c, 1, 1)[0], None))

    def _cmd_gy(self, c: P.Command) -> None:
        self._enqueue(_Queued("abs", None, self._ints(c, 1, 1)[0]))

    def _cmd_m(self, c: P.Command) -> None:
        self._enqueue(_Queued("abs", 0, 0))

    def _cmd_sis(self, c: P.Command) -> None:
        self._enqueue(_Queued("home", None, None))

    def _cmd_step(self, c: P.Command) -> None:
        u, v = self.step_size
        offsets = {"L": (-u, None), "R": (u, None), "F": (None, v), "B": (None, -v)}
        dx, dy = offsets[c.name]
        self._enqueue(_Queued("rel", dx, dy))

    def _cmd_k(self, c: P.Command) -> None:
        self._stop(controlled=False)

    def _cmd_i(self, c: P.Command) -> None:
        self._stop(controlled=True)

    def _cmd_vs(self, c: P.Command) -> None:
        """Velocity ("virtual joystick") mode [INFERRED]: R at once, runs until VS,0,0, K/I or a limit."""
        values = self._ints(c, 2, 2)
        if self._motion is not None and self._motion.kind != "velocity":
            raise _Refused(P.ErrorCode.NOT_IDLE)
        if self._motion is not None:  # replace the running velocity
            here = self._current_ms()
            if self._end_timer is not None:
                self._end_timer.cancel()
            self._motion = None
            self._pos_ms = here
        scale = self.options.microsteps_per_micron * (self.resolution_um if self.options.velocity_units == "user" else 1.0)
        v = (self.direction[0] * values[0] * scale, self.direction[1] * values[1] * scale)
        speed = math.hypot(*v)
        self.send(P.encode_move_done())
        if speed == 0:
            return
        here = self._pos_ms
        duration = math.inf
        axes = P.MotionBit(0)
        for axis, bit in ((0, P.MotionBit.X), (1, P.MotionBit.Y)):
            if v[axis] == 0:
                continue
            axes |= bit
            lo, hi = self._limits_ms[axis]
            room = (hi - here[axis]) if v[axis] > 0 else (lo - here[axis])
            duration = min(duration, max(0.0, room / v[axis]))
        end = (self._clamp(0, here[0] + v[0] * duration), self._clamp(1, here[1] + v[1] * duration))
        motion = _Motion(self.clock.now(), here, end, (v[0] / speed, v[1] / speed),
                         ((duration, speed, 0.0),), axes, kind="velocity", owes_r=False)
        self._motion = motion
        if duration <= 0:
            self._finish()
        else:
            self._end_timer = self.schedule(duration, self._finish)

    def _cmd_v(self, c: P.Command) -> None:
        """`V,z`: absolute focus move [INFERRED]; a bare `V` answers R (a real H117 does, MEBP notes)."""
        if not c.args:
            return self.send(P.encode_move_done())
        self._focus_enqueue("abs", self._ints(c, 1, 1)[0])

    def _focus_step(self, c: P.Command, up: bool) -> None:
        # `U,n` / `D,n`: n user units; a bare `U` / `D`: one step of the size `C` sets (manual §4.4)
        n = self._ints(c, 1, 1)[0] if c.args else self.focus_step
        plus = up == self.options.focus_up_is_plus
        self._focus_enqueue("rel", n if plus else -n)

    def _cmd_u(self, c: P.Command) -> None:
        self._need_focus()
        self._focus_step(c, up=True)

    def _cmd_d(self, c: P.Command) -> None:
        self._need_focus()
        self._focus_step(c, up=False)

    def _cmd_c(self, c: P.Command) -> None:
        """`C` → the focus step of a bare `U`/`D`; `C,w` sets it (answers 0), w > 0."""
        if not c.args:
            return self.send(P.encode_int(self.focus_step))
        value = self._ints(c, 1, 1)[0]
        if value <= 0:
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        self.focus_step = value
        self._ack()

    def _cmd_scz(self, c: P.Command) -> None:
        """`SCZ` / `SCZ,c`: the focus S-curve, as `SCS` is the stage's (stored, not modelled)."""
        value = self._percent(c, self.scz, 1000)
        if value is not None:
            self.scz = value

    def _cmd_pz(self, c: P.Command) -> None:
        """`PZ` → focus position (user units); `PZ,z` redefines it (refused while it moves)."""
        self._need_focus()
        if not c.args:
            return self.send(P.encode_int(self._focus_user()))
        value = self._ints(c, 1, 1)[0]
        self._redefine_focus(value)
        self._ack()

    def _redefine_focus(self, user: int) -> None:
        if self._focus_move is not None or self._focus_queue:
            raise _Refused(P.ErrorCode.NOT_IDLE)
        self._focus_origin_ms = self._focus_ms - user * self._focus_ms_per_unit

    def _cmd_smz(self, c: P.Command) -> None:
        self._need_focus()
        value = self._percent(c, self.smz, self.options.max_speed_percent)
        if value is not None:
            self.smz = value

    def _cmd_saz(self, c: P.Command) -> None:
        self._need_focus()
        value = self._percent(c, self.saz, self.options.max_speed_percent)
        if value is not None:
            self.saz = value

    # ------------------------------------------------------------- commands: position

    def _cmd_position(self, c: P.Command) -> None:
        x, y = self._user_position()
        self.send(P.encode_position(x, y, self._focus_user() if self.options.focus_fitted else 0))

    def _redefine(self, values: dict[int, int]) -> None:
        if self._busy():
            raise _Refused(P.ErrorCode.NOT_IDLE)
        for axis, user in values.items():
            self._origin_ms[axis] = self._pos_ms[axis] - self.direction[axis] * user * self._ms_per_unit
        self._ack()

    def _cmd_p(self, c: P.Command) -> None:
        if not c.args:
            return self._cmd_position(c)
        values = self._ints(c, 2, 3)
        if len(values) == 3 and self.options.focus_fitted:
            self._redefine_focus(values[2])
        self._redefine({0: values[0], 1: values[1]})

    def _cmd_ps(self, c: P.Command) -> None:
        if not c.args:
            x, y = self._user_position()
            return self.send(P.encode_position(x, y))
        values = self._ints(c, 2, 2)
        self._redefine({0: values[0], 1: values[1]})

    def _cmd_px(self, c: P.Command) -> None:
        if not c.args:
            return self.send(P.encode_int(self._user_position()[0]))
        self._redefine({0: self._ints(c, 1, 1)[0]})

    def _cmd_py(self, c: P.Command) -> None:
        if not c.args:
            return self.send(P.encode_int(self._user_position()[1]))
        self._redefine({1: self._ints(c, 1, 1)[0]})

    def _cmd_z(self, c: P.Command) -> None:
        if self.options.focus_fitted:
            self._redefine_focus(0)
        self._redefine({0: 0, 1: 0})

    def _cmd_status(self, c: P.Command) -> None:
        bits = self._status_bits()
        selector = c.arg_upper(0)
        if not selector:
            return self.send(P.encode_status(bits))
        if selector == "S":
            return self.send(P.encode_status(bits & (P.MotionBit.X | P.MotionBit.Y)))
        single = {"X": P.MotionBit.X, "Y": P.MotionBit.Y, "Z": P.MotionBit.Z, "A": P.MotionBit.A}
        if selector in single:
            return self.send(P.encode_int(1 if bits & single[selector] else 0))
        if selector.isdigit() and 1 <= int(selector) <= 9:
            return self.send(P.encode_int(0))  # filter/shutter axes: none fitted ([3RD-PARTY] 1.03)
        raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)

    def _cmd_latch(self, c: P.Command) -> None:
        self.send(P.encode_int(int(self.limit_latch)))
        self.limit_latch = P.LimitBit(0)

    def _limits_active(self) -> P.LimitBit:
        bits = P.LimitBit(0)
        x, y = self._current_ms()
        (xlo, xhi), (ylo, yhi) = self._limits_ms
        if x >= xhi:
            bits |= P.LimitBit.PLUS_X
        if x <= xlo:
            bits |= P.LimitBit.MINUS_X
        if y >= yhi:
            bits |= P.LimitBit.PLUS_Y
        if y <= ylo:
            bits |= P.LimitBit.MINUS_Y
        if self.options.focus_fitted:
            z, (zlo, zhi) = self._focus_now_ms(), self._focus_limits_ms
            if z >= zhi:
                bits |= P.LimitBit.PLUS_Z
            if z <= zlo:
                bits |= P.LimitBit.MINUS_Z
        return bits

    def _cmd_lmt(self, c: P.Command) -> None:
        self.send(P.encode_limits_active(int(self._limits_active())))

    # ------------------------------------------------------------- commands: settings

    def _cmd_res(self, c: P.Command) -> None:
        selector = c.arg_upper(0)
        if not selector:
            raise _Refused(P.ErrorCode.STRING_PARSE)
        if selector == "Z":
            self._need_focus()
            if len(c.args) == 1:
                return self.send(P.encode_float(self.focus_resolution_um))
            value = P.parse_float_arg(c, 1)
            if not (math.isfinite(value) and 1e-3 <= value <= 1e4):
                raise _Refused(P.ErrorCode.VALUE_OUT_OF_RANGE)  # [INFERRED] range
            if self._focus_move is not None:
                raise _Refused(P.ErrorCode.NOT_IDLE)  # [INFERRED]
            user = self._focus_user()
            self.focus_resolution_um = value
            self._focus_origin_ms = self._focus_ms - user * self._focus_ms_per_unit
            return self._ack()
        if selector not in ("S", "X", "Y"):
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        if len(c.args) == 1:
            return self.send(P.encode_float(self.resolution_um))
        value = P.parse_float_arg(c, 1)
        if not (math.isfinite(value) and 1e-3 <= value <= 1e4):
            raise _Refused(P.ErrorCode.VALUE_OUT_OF_RANGE)  # [INFERRED] range
        self.resolution_um = value
        self._ack()

    def _percent(self, c: P.Command, current: int, high: int) -> int | None:
        if not c.args:
            self.send(P.encode_int(current))
            return None
        value = P.parse_int_arg(c, 0)
        if not 1 <= value <= high:
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        self._ack()
        return value

    def _cmd_sms(self, c: P.Command) -> None:
        value = self._percent(c, self.sms, self.options.max_speed_percent)
        if value is not None:
            self.sms = value

    def _cmd_sas(self, c: P.Command) -> None:
        value = self._percent(c, self.sas, self.options.max_speed_percent)
        if value is not None:
            self.sas = value

    def _cmd_scs(self, c: P.Command) -> None:
        value = self._percent(c, self.scs, 1000)
        if value is not None:
            self.scs = value

    def _cmd_x(self, c: P.Command) -> None:
        if not c.args:
            return self.send(P.encode_pair(*self.step_size))
        self.step_size = tuple(self._ints(c, 2, 2))
        self._ack()

    def _cmd_blsh(self, c: P.Command) -> None:
        if not c.args:
            return self.send(P.encode_pair(*self.backlash))
        values = self._ints(c, 1, 2)
        if values[0] not in (0, 1):
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        self.backlash = (values[0], values[1] if len(values) > 1 else self.backlash[1])
        self._ack()

    def _cmd_dir(self, c: P.Command) -> None:
        value = self._ints(c, 1, 1)[0]  # no query form ([3RD-PARTY] manual 4.3): bare XD → E,4
        if value not in (-1, 1):
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        if self._busy():
            raise _Refused(P.ErrorCode.NOT_IDLE)
        axis = 0 if c.name == "XD" else 1
        user = self._to_user(axis, self._pos_ms[axis])
        self.direction[axis] = value
        self._origin_ms[axis] = self._pos_ms[axis] - value * user * self._ms_per_unit
        self._ack()

    def _cmd_h(self, c: P.Command) -> None:
        # Bare H disables the joystick, H,0 enables it ([3RD-PARTY] sweepme, firmware 1.03).
        self.joystick_enabled = self.options.joystick_fitted and c.arg_upper(0) in ("0", "3")
        self._ack()

    def _cmd_j(self, c: P.Command) -> None:
        self.joystick_enabled = self.options.joystick_fitted
        self._ack()

    def _cmd_comp(self, c: P.Command) -> None:
        if not c.args:
            return self.send(P.encode_int(self.comp))
        value = P.parse_int_arg(c, 0)
        if value not in (0, 1):
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        self.comp = value
        self._ack()

    def _cmd_error(self, c: P.Command) -> None:
        value = P.parse_int_arg(c, 0) if c.args else None
        if value not in (0, 1):
            raise _Refused(P.ErrorCode.STRING_PARSE if value is None else P.ErrorCode.ARG1_OUT_OF_RANGE)
        self.error_text_mode = value == 1
        self._ack()

    def _cmd_baud(self, c: P.Command) -> None:
        if not c.args:
            raise _Refused(P.ErrorCode.STRING_PARSE)
        code = P.parse_int_arg(c, 0)
        if code not in P.BAUD_CODES:
            raise _Refused(P.ErrorCode.ARG1_OUT_OF_RANGE)
        self._ack()  # then the port changes speed (a pty has none)
        self.baud = P.BAUD_CODES[code]

    # ------------------------------------------------------------- commands: identity

    def _cmd_info(self, c: P.Command) -> None:
        if not self.options.joystick_fitted:
            joystick = "JOYSTICK NOT FITTED"
        else:
            joystick = "JOYSTICK ACTIVE" if self.joystick_enabled else "JOYSTICK NOT ACTIVE"
        self.send(P.encode_block([
            "PROSCAN INFORMATION", "DSP_1 IS 4 AXIS STEPPER VERSION 1.3", "DSP_2 IS NOT FITTED",
            "DRIVE CHIPS 110000", joystick, f"STAGE = {self.options.stage_name}", f"FOCUS = {self._focus_line()}",
            "FOURTH = NONE", "FILTER_1 = NONE", "FILTER_2 = NONE", "SHUTTERS = 000", "LED = 0000",
            "AUTOFOCUS = NONE", "VIDEO = NONE", "HARDWARE REV A",
        ]))

    def _cmd_stage(self, c: P.Command) -> None:
        o = self.options
        self.send(P.encode_block([
            f"STAGE = {o.stage_name}", f"TYPE = {o.stage_type}",
            f"SIZE_X = {round((o.x_limits_um[1] - o.x_limits_um[0]) / 1000)} MM",
            f"SIZE_Y = {round((o.y_limits_um[1] - o.y_limits_um[0]) / 1000)} MM",
            f"MICROSTEPS/MICRON = {o.microsteps_per_micron}", "LIMITS = NORMALLY CLOSED",
        ]))

    def _focus_line(self) -> str:
        return self.options.focus_name if self.options.focus_fitted else "NONE"

    def _cmd_focus(self, c: P.Command) -> None:
        lines = [f"FOCUS = {self._focus_line()}"]
        if self.options.focus_fitted:  # [INFERRED] what else the block says
            o = self.options
            lines += [f"MICROSTEPS/MICRON = {o.focus_microsteps_per_micron}",
                      f"RANGE = {round(o.focus_limits_um[1] - o.focus_limits_um[0])} UM"]
        self.send(P.encode_block(lines))

    def _cmd_filter(self, c: P.Command) -> None:
        # python-microscope's ProScanIII probes `FILTER 1..3` and reads up to END.
        number = P.parse_int_arg(c, 0) if c.args else None
        if number not in (1, 2, 3):
            raise _Refused(P.ErrorCode.INVALID_WHEEL)
        self.send(P.encode_block([f"FILTER_{number} = NONE"]))

    def _cmd_version(self, c: P.Command) -> None:
        self.send(P.encode_line(self.options.version))

    def _cmd_date(self, c: P.Command) -> None:
        self.send(P.encode_date(*self.options.date_lines))

    def _cmd_serial(self, c: P.Command) -> None:
        self.send(P.encode_line(self.options.serial_number))

    def _cmd_errorstat(self, c: P.Command) -> None:
        self.send(P.encode_block(["NONE"]))


class _Refused(Exception):
    """A command the controller answers with `E,code`."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = int(code)

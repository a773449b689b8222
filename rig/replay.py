"""Replay of a recorded session (issue 7): the recorded wire, camera and clock, standing in for the rig.

    recording = read_recording("sessions/run.mcap")     # tolerates a cut file (after a crash)
    session = ReplaySession(recording)
    rig = session.build_rig()                          # the real drivers on replay transports
    ... run the orchestrator on `rig` ...
    session.finish()                                   # identical, or the first divergence

`ReplayTransport` offers the `SerialTransport` interface: a read returns the next
recorded reply on its port, a write is checked against the next recorded request.
The port messages are replayed in their recorded order across all ports, so a
controller that talks to the ports in another order diverges too. A read with no
recorded reply next times out, as it did in the session. The first mismatch is kept
(`session.divergence`: time, port, expected and actual bytes, the state and the last
estimate the caller noted) and raised as `ReplayDivergence`, so the run ends in fault.

`ReplayClock` follows the recorded times: a served reply or frame moves it to the
time it was recorded (never back), `sleep` moves it on as the drivers ask.
`ReplayCamera` serves the recorded frames with their recorded times (a frame whose
image was not kept, or was kept downscaled, comes back as the nearest earlier kept
image at full size: vision on it is not what the session saw, which is why replay
normally feeds back the recorded estimates, see orient/recording/replay_run.py).

A truncated file (cut mid-chunk, as a crash leaves it) is read up to its last whole
record (`Recording.truncated`, `Recording.problem`); replaying past its end raises
`RecordingEnded`, and `finish()` says where it ended.
"""

from __future__ import annotations

import json
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from .camera import Frame
from .config import rig_config_from_dict
from .errors import DeviceError, DeviceTimeout, RunInterrupted
from .recorder import END_TOPIC, FRAME_TOPIC, IMAGE_TOPIC, INTERRUPT_TOPIC, PORT_PREFIX
from .rig import ManipulatorFrame, Rig, build_drivers
from .safety import SafetyLimits

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F


class RecordingError(ValueError):
    """The file is not a readable recording; the message names the file and what is wrong."""


class ReplayDivergence(DeviceError):
    """What the controller sent differs from what was recorded (the first place it did)."""


class RecordingEnded(DeviceError):
    """The replay went past the end of a truncated recording."""


@dataclass
class RecordedMessage:
    topic: str
    log_time_ns: int
    sequence: int
    data: bytes
    encoding: str

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass
class Recording:
    """Everything read from one MCAP file, in file order."""

    path: Path
    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)   # topic → schema name
    truncated: bool = False
    problem: str | None = None
    footer: bool = False

    @property
    def closed(self) -> bool:
        """Closed by the recorder: its /session/end message is there."""
        return any(m.topic == END_TOPIC for m in self.messages)

    @property
    def complete(self) -> bool:
        """Closed, and the run ran to its end (not stopped by a signal; older files: closed)."""
        ends = self.json(END_TOPIC)
        return bool(ends) and bool(ends[-1][1].get("complete", True))

    @property
    def interrupt(self) -> dict | None:
        """The stop signal that ended the session (/session/interrupt: signal, t_s, port_messages), or None."""
        stops = self.json(INTERRUPT_TOPIC)
        return stops[0][1] if stops else None

    @property
    def topics(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.messages:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        return counts

    def topic(self, name: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic == name]

    def json(self, name: str) -> list[tuple[float, Any]]:
        """(log time s, payload) of every JSON message on a topic."""
        return [(m.log_time_ns / 1e9, m.json()) for m in self.messages if m.topic == name]

    def end_summary(self) -> dict | None:
        ends = self.json(END_TOPIC)
        return ends[-1][1].get("summary") if ends else None

    def end_s(self) -> float:
        return max((m.log_time_ns for m in self.messages), default=0) / 1e9


# --- reading ------------------------------------------------------------------------


class _Cut(Exception):
    """The buffer ends inside a record."""


class _Buf:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise _Cut()
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u8(self) -> int:
        return self.take(1)[0]

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode("utf-8")

    def bytes_(self) -> bytes:
        return self.take(self.u32())

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out: dict[str, str] = {}
        while self.pos < end:
            k = self.string()
            out[k] = self.string()
        return out

    @property
    def left(self) -> int:
        return len(self.data) - self.pos


def _records(buf: _Buf) -> Iterator[tuple[int, _Buf]]:
    """(opcode, record body) of each whole record; stops at a cut one (raises _Cut)."""
    while buf.left:
        opcode = buf.u8()
        length = buf.u64()
        yield opcode, _Buf(buf.take(length))


def _decompress(compression: str, data: bytes, size: int) -> tuple[bytes, bool]:
    """Chunk data uncompressed; (what could be recovered, whether it is whole)."""
    if compression == "":
        return data, len(data) >= size
    if compression == "zstd":
        import zstandard

        try:
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size), True
        except zstandard.ZstdError:
            out = zstandard.ZstdDecompressor().decompressobj()
            try:
                return out.decompress(data), False
            except zstandard.ZstdError:
                return b"", False
    if compression == "lz4":
        import lz4.frame

        try:
            return lz4.frame.decompress(data), True
        except RuntimeError:
            return b"", False
    raise RecordingError(f"unsupported chunk compression {compression!r}")


class _Reader:
    def __init__(self, rec: Recording) -> None:
        self.rec = rec
        self.channels: dict[int, tuple[str, str]] = {}
        self.schema_names: dict[int, str] = {}

    def inner(self, opcode: int, body: _Buf) -> None:
        if opcode == _OP_SCHEMA:
            sid = body.u16()
            self.schema_names[sid] = body.string()
        elif opcode == _OP_CHANNEL:
            cid, sid = body.u16(), body.u16()
            topic, encoding = body.string(), body.string()
            self.channels[cid] = (topic, encoding)
            self.rec.schemas[topic] = self.schema_names.get(sid, "")
        elif opcode == _OP_MESSAGE:
            cid, seq, log_time, _publish = body.u16(), body.u32(), body.u64(), body.u64()
            topic, encoding = self.channels.get(cid, (f"channel {cid}", ""))
            self.rec.messages.append(RecordedMessage(topic, log_time, seq, body.data[body.pos:], encoding))

    def chunk(self, body: _Buf) -> str | None:
        """Records of one chunk; the problem if it was cut (what it held up to the cut is kept)."""
        body.u64(), body.u64()
        size, _crc = body.u64(), body.u32()
        compression = body.string()
        n = body.u64()
        data = body.data[body.pos:body.pos + n]
        raw, whole = _decompress(compression, data, size)
        inner = _Buf(raw)
        try:
            for opcode, rec in _records(inner):
                self.inner(opcode, rec)
        except _Cut:
            whole = False
        return None if whole else f"a chunk is cut short ({len(data)} of {n} compressed bytes)"


def read_recording(path: str | Path) -> Recording:
    """Every message, schema and metadata record of an MCAP file, reading past nothing that is whole.

    Raises RecordingError naming the file when it cannot be read as MCAP at all.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read the recording: {exc.strerror or exc}") from exc
    if not data.startswith(MAGIC):
        what = "empty file" if not data else f"starts with {data[:8]!r}"
        raise RecordingError(f"{path}: not an MCAP recording ({what}, expected the MCAP magic)")
    rec = Recording(path)
    reader = _Reader(rec)
    buf = _Buf(data)
    buf.take(len(MAGIC))
    data_end = False
    while True:
        if not buf.left:
            rec.truncated, rec.problem = True, rec.problem or "the file ends without an MCAP footer"
            break
        start = buf.pos
        try:
            opcode = buf.u8()
            length = buf.u64()
        except _Cut:
            rec.truncated, rec.problem = True, f"the file is cut inside a record header at byte {start}"
            break
        if length > buf.left:
            rec.truncated = True
            rec.problem = f"the file is cut at byte {len(data)}, inside a record of {length} bytes at byte {start}"
            if opcode == _OP_CHUNK:  # recover what the cut chunk still holds
                try:
                    reader.chunk(_Buf(buf.data[buf.pos:]))
                except (_Cut, RecordingError):
                    pass
            break
        body = _Buf(buf.take(length))
        try:
            if opcode == _OP_CHUNK:
                problem = reader.chunk(body)
                if problem:
                    rec.truncated, rec.problem = True, problem
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                reader.inner(opcode, body)
            elif opcode == _OP_METADATA:
                name = body.string()
                rec.metadata[name] = body.string_map()
            elif opcode == _OP_DATA_END:
                data_end = True
            elif opcode == _OP_FOOTER:
                rec.footer = True
                if not data_end:   # rig.recorder's open footer: the recorder did not close the file
                    rec.truncated = True
                    rec.problem = ("the file ends at an open footer, without its summary: the recorder did not "
                                   "close it (the process was killed?); read up to its last flushed chunk")
                break
        except (_Cut, UnicodeDecodeError) as exc:
            raise RecordingError(f"{path}: corrupt record (opcode 0x{opcode:02x}) at byte {start}: {exc!r}") from exc
    return rec


def metadata_json(rec: Recording, name: str) -> dict[str, Any]:
    """A metadata record with its JSON values decoded (plain strings kept)."""
    out: dict[str, Any] = {}
    for key, value in rec.metadata.get(name, {}).items():
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


# --- replay -----------------------------------------------------------------------------


class ReplayClock:
    """Follows the recorded times: `at(t)` moves to a recorded time (never back), `sleep` moves on."""

    def __init__(self, t0_s: float = 0.0) -> None:
        self._t = t0_s

    def now(self) -> float:
        return self._t

    def sleep(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot sleep a negative time: {dt_s} s")
        self._t += dt_s

    def at(self, t_s: float) -> None:
        if t_s > self._t:
            self._t = t_s


@dataclass
class PortRecord:
    port: str
    direction: str
    data: bytes
    t_s: float
    seq: int


def _show(data: bytes | None) -> str | None:
    return None if data is None else data.decode("latin-1")


class ReplaySession:
    """The recorded port traffic and frames, served in order; the first divergence kept."""

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        self.clock = ReplayClock()
        self.records: list[PortRecord] = []
        for m in recording.messages:
            if m.topic.startswith(PORT_PREFIX):
                p = m.json()
                self.records.append(PortRecord(p["port"], p["direction"], p["data"].encode("latin-1"),
                                               float(p["t_s"]), int(p["seq"])))
        self.pos = 0
        self.divergence: dict[str, Any] | None = None
        self.interrupt = recording.interrupt       # where a stop signal came in the session, if one did
        self.interrupted: dict[str, Any] | None = None   # ... once the replay got there
        self.safe_stop_divergence: dict[str, Any] | None = None
        self.ended: str | None = None
        self.state: str | None = None          # noted by the caller (orchestrator state)
        self.last_estimate: Any = None         # noted by the caller
        self.compared = 0

    # --- serving -----------------------------------------------------------------------

    def peek(self) -> PortRecord | None:
        return self.records[self.pos] if self.pos < len(self.records) else None

    def take(self) -> PortRecord:
        rec = self.records[self.pos]
        self.pos += 1
        self.compared += 1
        self.clock.at(rec.t_s)
        return rec

    def check(self) -> None:
        """Refuse to go on after a divergence or past a cut recording's end; stop where the session was stopped."""
        if self.divergence is not None:
            raise ReplayDivergence("replay already diverged", port=self.divergence["port"])
        if self.safe_stop_divergence is not None:
            raise ReplayDivergence("the safe stop's replay already diverged", port=self.safe_stop_divergence["port"])
        if self.ended is not None:
            raise RecordingEnded(self.ended, port="recording")
        if self.interrupt is not None and self.interrupted is None \
                and self.pos >= int(self.interrupt.get("port_messages", 0)):
            raise self.interrupt_here()

    def interrupt_here(self) -> RunInterrupted:
        """The session was stopped by a signal here: the same to the replayed run (its safe stop follows)."""
        name = str(self.interrupt.get("signal", "SIGINT"))   # type: ignore[union-attr]
        self.clock.at(float(self.interrupt.get("t_s", self.clock.now())))   # type: ignore[union-attr]
        self.interrupted = {"signal": name, "t_s": self.clock.now(), "messages": self.compared}
        return RunInterrupted(name)

    def at_end(self, port: str) -> bool:
        """Past the last port message: on a truncated recording, the replay ends here."""
        if self.peek() is not None:
            return False
        if self.recording.truncated:
            raise self.ended_here(port)
        return True

    def ended_here(self, port: str) -> RecordingEnded:
        """The replay ends here: the recording was cut short (its problem noted), replayed up to now."""
        self.ended = (f"the recording ends at t = {self.clock.now():.6f} s "
                      f"({self.recording.problem}); replayed up to there")
        return RecordingEnded(self.ended, port=port)

    def out_of_records(self, port: str, message: str) -> BaseException:
        """The controller asked for more than the recording holds: where a signal stopped the session, its end
        if it was cut short, else a divergence."""
        if self.interrupt is not None and self.interrupted is None:
            return self.interrupt_here()
        return self.ended_here(port) if self.recording.truncated else self.diverge_other(port, message)

    def _first(self, divergence: dict[str, Any]) -> None:
        """Keep the first divergence: of the run up to a stop signal, or of the safe stop after it."""
        if self.interrupted is not None:
            self.safe_stop_divergence = self.safe_stop_divergence or divergence
        elif self.divergence is None:
            self.divergence = divergence

    def diverge(self, port: str, expected: PortRecord | None, actual: bytes | None, action: str) -> ReplayDivergence:
        if self.divergence is None:
            self._first({
                "t_s": self.clock.now(),
                "port": port,
                "action": action,
                "seq": None if expected is None else expected.seq,
                "expected": None if expected is None else {"port": expected.port, "direction": expected.direction,
                                                           "data": _show(expected.data), "t_s": expected.t_s},
                "actual": {"port": port, "direction": "tx" if action == "write" else action, "data": _show(actual)},
                "state": self.state,
                "last_estimate": self.last_estimate,
            })
        exp = "nothing more" if expected is None else f"{expected.direction} {expected.data!r} on {expected.port}"
        return ReplayDivergence(f"replay diverged: the controller's {action} {actual!r}, the recording has {exp}",
                                port=port)

    def diverge_other(self, port: str, message: str) -> ReplayDivergence:
        if self.divergence is None:
            self._first({"t_s": self.clock.now(), "port": port, "action": "other", "seq": None,
                         "expected": None, "actual": None, "message": message, "state": self.state,
                         "last_estimate": self.last_estimate})
        return ReplayDivergence(message, port=port)

    def finish(self) -> dict[str, Any]:
        """The verdict: identical (up to the end of a cut file) or the first divergence."""
        rest = self.peek()
        if self.divergence is None and self.ended is None and self.interrupted is None and rest is not None:
            if self.recording.truncated:
                pass
            else:
                self.divergence = {
                    "t_s": self.clock.now(), "port": rest.port, "action": "end", "seq": rest.seq,
                    "expected": {"port": rest.port, "direction": rest.direction, "data": _show(rest.data),
                                 "t_s": rest.t_s},
                    "actual": None, "state": self.state, "last_estimate": self.last_estimate,
                    "message": f"the run ended; the recording goes on with {len(self.records) - self.pos} "
                               "port message(s)"}
        return {
            "identical": self.divergence is None,
            "messages": self.compared,
            "recorded_messages": len(self.records),
            "first_divergence": self.divergence,
            "truncated": self.recording.truncated,
            "complete": self.recording.complete,
            "closed": self.recording.closed,
            "interrupted": self.interrupted,
            "safe_stop_identical": None if self.interrupted is None else self.safe_stop_divergence is None,
            "safe_stop_divergence": self.safe_stop_divergence,
            "ended": self.ended,
            "problem": self.recording.problem,
        }

    # --- the rig ---------------------------------------------------------------------------

    def transports(self, names: list[str] | None = None) -> dict[str, "ReplayTransport"]:
        rig_meta = metadata_json(self.recording, "rig")
        names = names or rig_meta.get("ports") or sorted({r.port for r in self.records})
        timeouts = {}
        config = rig_meta.get("config", {})
        for name in names:
            timeouts[name] = float(config.get(name, {}).get("timeout_s", 1.0))
        return {name: ReplayTransport(self, name, timeout_s=timeouts[name]) for name in names}

    def build_rig(self) -> Rig:
        """The real drivers, on replay transports, with the recorded configuration, frames and limits."""
        rig_meta = metadata_json(self.recording, "rig")
        if "config" not in rig_meta:
            raise RecordingError(f"{self.recording.path}: no rig metadata (configuration) in the recording")
        config = rig_config_from_dict(rig_meta["config"], source=f"{self.recording.path} (rig metadata)")
        limits = SafetyLimits.from_config(config)
        for key, value in rig_meta.get("limits", {}).items():
            setattr(limits, key, float(value))
        transports = self.transports(rig_meta.get("ports"))
        drivers = build_drivers(config, transports, limits)
        frames = {name: ManipulatorFrame(tuple(f["origin_um"]), tuple(f["approach_dir"]),
                                         None if f.get("axes") is None else tuple(tuple(a) for a in f["axes"]))
                  for name, f in rig_meta.get("frames", {}).items()}
        if not frames:
            frames = {name: ManipulatorFrame.from_config(getattr(config, name), getattr(config.calibration, name))
                      for name in ("holding", "injection")}
        return Rig(config=config, clock=self.clock, camera=ReplayCamera(self), limits=limits, frames=frames,
                   transports=transports, **drivers)  # type: ignore[arg-type]


class ReplayTransport:
    """A port that answers with the recorded replies and checks what the controller sends."""

    def __init__(self, session: ReplaySession, name: str, timeout_s: float = 1.0) -> None:
        self.session = session
        self.name = name
        self.url = f"replay:{name}"
        self.clock = session.clock
        self.timeout_s = timeout_s
        self.poll_s = 0.001
        self.lock = threading.RLock()
        self.taps: list = []
        self.bytes_written = 0
        self.bytes_pulled = 0
        self._last_request = b""
        self._last_reply = b""

    @property
    def last_exchange(self) -> str:
        if not self._last_request and not self._last_reply:
            return "none yet"
        return f"sent {self._last_request!r}, got {self._last_reply!r}"

    def _tap(self, direction: str, data: bytes) -> None:
        for tap in self.taps:
            tap(self.name, direction, data, self.clock.now())

    def write(self, data: bytes) -> None:
        s = self.session
        s.check()
        data = bytes(data)
        rec = s.peek()
        if rec is None and s.at_end(self.name):
            raise s.diverge(self.name, None, data, "write")
        if rec is None or rec.port != self.name or rec.direction != "tx" or rec.data != data:
            raise s.diverge(self.name, rec, data, "write")
        s.take()
        self.bytes_written += len(data)
        self._last_request, self._last_reply = data, b""
        self._tap("tx", data)

    def _reply(self, what: str, timeout_s: float | None) -> bytes:
        s = self.session
        s.check()
        rec = s.peek()
        if rec is None:
            s.at_end(self.name)
        if rec is not None and rec.port == self.name and rec.direction == "rx":
            s.take()
            self.bytes_pulled += len(rec.data)
            self._last_reply = rec.data
            self._tap("rx", rec.data)
            return rec.data
        timeout = self.timeout_s if timeout_s is None else timeout_s
        self.clock.at(self.clock.now() + timeout)
        exc = DeviceTimeout(f"no {what} within {timeout:g} s (got b'')", port=self.name,
                            last_exchange=self.last_exchange)
        exc.partial = b""  # type: ignore[attr-defined]
        raise exc

    def read_until(self, terminator: bytes, timeout_s: float | None = None) -> bytes:
        return self._reply(f"reply ending in {terminator!r}", timeout_s)

    def read_exact(self, n_bytes: int, timeout_s: float | None = None) -> bytes:
        return self._reply(f"{n_bytes} bytes", timeout_s)

    def read_available(self) -> bytes:
        s = self.session
        s.check()
        rec = s.peek()
        if rec is not None and rec.port == self.name and rec.direction == "rx":
            return self._reply("reply", 0.0)
        return b""

    def discard_input(self) -> bytes:
        s = self.session
        s.check()
        rec = s.peek()
        if rec is not None and rec.port == self.name and rec.direction == "discard":
            s.take()
            self._tap("discard", rec.data)
            return rec.data
        return b""

    def close(self) -> None:
        pass


class ReplayCamera:
    """The recorded frames at their recorded times (a grab past the last recorded frame diverges)."""

    def __init__(self, session: ReplaySession) -> None:
        self.session = session
        rec = session.recording
        self.infos = [m.json() for m in rec.messages if m.topic == FRAME_TOPIC]
        self.images = {m.sequence: m.data for m in rec.messages if m.topic == IMAGE_TOPIC}
        self.index = 0
        self._last: np.ndarray | None = None

    def _image(self, info: dict) -> np.ndarray:
        h, w = int(info["height_px"]), int(info["width_px"])
        blob = self.images.get(int(info["index"]))
        if blob is not None:
            from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

            msg = CompressedImage()
            msg.ParseFromString(blob)
            img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                if img.shape != (h, w):
                    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)
                self._last = img
        if self._last is None or self._last.shape != (h, w):
            self._last = np.zeros((h, w), np.uint8)
        return self._last

    def grab(self) -> Frame:
        s = self.session
        s.check()
        if self.index >= len(self.infos):
            raise s.out_of_records("camera", f"the controller grabbed frame {self.index}; "
                                             f"the recording has {len(self.infos)} frame(s)")
        info = self.infos[self.index]
        self.index += 1
        t_s = float(info["t_s"])
        s.clock.at(float(info.get("clock_s", t_s)))   # the clock as the run's grab left it (older files: t_s)
        return Frame(self._image(info), t_s, None)

    def close(self) -> None:
        pass

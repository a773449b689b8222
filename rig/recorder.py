"""The session recorder: one MCAP file per run, written as the run goes (issue 7).

    recorder = Recorder("sessions/run.mcap", metadata={"session": {...}})
    recorder.attach(rig)            # taps every port, wraps the camera, notes the rig
    ... run, with `recorder` among the orchestrator's observers ...
    recorder.close(summary)         # a /session/end message, then the MCAP summary

Topics (JSON schemas unless said; times on the run's clock, in ns):

| topic | one message per | payload |
| --- | --- | --- |
| `/ports/<name>` | write, read line/frame, discard | port, direction (tx/rx/discard), seq, t_s, data |
| `/camera/frame` | camera grab | index, t_s, width_px, height_px, image (bool), scale |
| `/camera/image` | recorded frame | `foxglove.CompressedImage` (protobuf): JPEG or PNG |
| `/truth/camera` | grab on the emulated bench | the camera emulator's truth for that frame |
| `/orchestrator/state` | state entered | state, reason |
| `/vision/estimate` | estimate (bench frame) | the orchestrator's on_estimate payload |
| `/vision/image_estimate` | estimate (image px) | zona px ellipse, polar body px (what replay feeds back) |
| `/vision/annotations` | estimate | `foxglove.ImageAnnotations` (protobuf): the zona and polar body vision saw, over `/camera/image` |
| `/vision/sharpness` | focus measure (refocus) | index, x_px, y_px, half_px, sharpness (what replay feeds back) |
| `/control/decision` | control step | e, ė, d, d', P ... (on_decision payload) |
| `/truth` | truth sample (emulated) | the hidden bench's truth |
| `/session/interrupt` | stop signal (SIGINT/SIGTERM) | signal, abort, t_s, port_messages, frames (where replay stops) |
| `/session/end` | close | complete, interrupted, t_s, summary |

`data` of a port message is the bytes as latin-1 text (one character per byte, so it
reads as the protocol's ASCII in Foxglove and `data.encode("latin-1")` gives the bytes
back exactly). `seq` counts every message on that port, both directions, from 0.

Metadata records (`session`, `rig`, ...) hold JSON text per key: seed, scenario, rig
configuration, software version, controller and gains; only `session.wall_time_utc`
names the wall time, so the same emulated run gives the same messages.

Crash safety: the writer wakes every 0.2 s (`batch_s`) and closes the open chunk once it
spans 0.5 s (`chunk_span_s`) of the run's clock or of wall time, or reaches `chunk_size`
bytes. Each closed chunk goes to the file in one write() call together with a footer
that says "no summary" (`CrashSafeFile`); the next chunk overwrites that footer. So at
every moment, even after a SIGKILL, the file is a valid MCAP ending at a record boundary
with a footer, which `mcap.reader.make_reader(...).iter_messages()` reads (it finds no
summary and reads the data section linearly), up to at most a second before the kill.
Closing writes the real summary and footer. `rig.replay.read_recording` tells such a file
(no DataEnd before its footer) as truncated.

Log times are strictly increasing per channel: a message at the same clock time as
the one before it on its channel (many bytes move within one simulated instant) is
nudged 1 ns past it; the exact clock time is in the payload's `t_s`.

The run's thread only queues what it saw; one writer thread encodes and writes, in the
order queued (the same order from run to run), in batches: waking per message cost the
latency-bound emulated run a quarter of its wall time in thread switches.
`FrameEncoding` says how (JPEG quality, PNG for lossless, a scale factor, every
Nth frame); every grab is listed on `/camera/frame` whether its image is kept or not.
"""

from __future__ import annotations

import json
import math
import os
import queue
import struct
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from mcap.writer import CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from .camera import Frame

PORT_PREFIX = "/ports/"
FRAME_TOPIC, IMAGE_TOPIC, CAMERA_TRUTH_TOPIC = "/camera/frame", "/camera/image", "/truth/camera"
STATE_TOPIC, ESTIMATE_TOPIC, IMAGE_ESTIMATE_TOPIC = "/orchestrator/state", "/vision/estimate", "/vision/image_estimate"
DECISION_TOPIC, TRUTH_TOPIC, END_TOPIC = "/control/decision", "/truth", "/session/end"
SHARPNESS_TOPIC, INTERRUPT_TOPIC = "/vision/sharpness", "/session/interrupt"
ANNOTATION_TOPIC = "/vision/annotations"
PROFILE = "oocyte-orient"

_NUM = {"type": ["number", "null"]}
_SCHEMAS: dict[str, dict] = {
    "oocyte_orient.PortMessage": {
        "title": "bytes on a serial port: one write, one line/frame read, or discarded junk",
        "type": "object",
        "properties": {"port": {"type": "string"}, "direction": {"enum": ["tx", "rx", "discard"]},
                       "seq": {"type": "integer"}, "t_s": {"type": "number"},
                       "data": {"type": "string", "description": "the bytes as latin-1 text"}},
        "required": ["port", "direction", "seq", "t_s", "data"],
    },
    "oocyte_orient.FrameInfo": {
        "title": "one camera grab",
        "type": "object",
        "properties": {"index": {"type": "integer"}, "t_s": {"type": "number"}, "width_px": {"type": "integer"},
                       "height_px": {"type": "integer"}, "image": {"type": "boolean"}, "scale": {"type": "number"},
                       "format": {"type": "string"},
                       "clock_s": {"type": "number", "description": "the rig's clock when the grab returned "
                                   "(the frame's own t_s is the bench's time it shows; replay's clock goes here)"}},
    },
    "oocyte_orient.State": {
        "title": "orchestrator state entered",
        "type": "object",
        "properties": {"state": {"type": "string"}, "reason": {"type": ["string", "null"]}},
    },
    "oocyte_orient.Estimate": {
        "title": "vision estimate in the bench frame (µm, rad)",
        "type": "object",
        "properties": {"frame_t_s": _NUM, "zona": {"type": ["object", "null"]},
                       "polar_body_um": {"type": ["array", "null"]}, "orientation_rad": _NUM},
    },
    "oocyte_orient.ImageEstimate": {
        "title": "vision estimate in image pixels (what replay feeds back to the orchestrator)",
        "type": "object",
        "properties": {"index": {"type": "integer"}, "zona": {"type": ["object", "null"]},
                       "polar_body": {"type": ["object", "null"]}, "orientation_rad": _NUM},
    },
    "oocyte_orient.Sharpness": {
        "title": "a focus measure of a frame window (the refocus on the polar body; replay feeds it back)",
        "type": "object",
        "properties": {"index": {"type": "integer"}, "x_px": _NUM, "y_px": _NUM, "half_px": _NUM,
                       "sharpness": _NUM},
    },
    "oocyte_orient.Decision": {
        "title": "one control step: e, d, d', P",
        "type": "object",
        "properties": {"cycle": {"type": "integer"}, "step": {"type": "integer"}, "error_rad": _NUM,
                       "d_um": _NUM, "d_prime_um": _NUM, "P_um": {"type": "array"}},
    },
    "oocyte_orient.Truth": {"title": "emulated bench ground truth (evaluation only)", "type": "object"},
    "oocyte_orient.Interrupt": {
        "title": "a stop signal came: the run goes to its safe state (abort: a second one cut that short)",
        "type": "object",
        "properties": {"signal": {"type": "string"}, "abort": {"type": "boolean"}, "t_s": {"type": "number"},
                       "port_messages": {"type": "integer", "description": "port messages recorded before it"},
                       "frames": {"type": "integer"}},
    },
    "oocyte_orient.SessionEnd": {
        "title": "the recording was closed (complete: the run ran to its end; interrupted: a signal stopped it)",
        "type": "object",
        "properties": {"complete": {"type": "boolean"}, "interrupted": {"type": ["object", "null"]},
                       "t_s": {"type": "number"}, "summary": {"type": ["object", "null"]}},
    },
}
_TOPIC_SCHEMA = {
    FRAME_TOPIC: "oocyte_orient.FrameInfo", STATE_TOPIC: "oocyte_orient.State",
    ESTIMATE_TOPIC: "oocyte_orient.Estimate", IMAGE_ESTIMATE_TOPIC: "oocyte_orient.ImageEstimate",
    SHARPNESS_TOPIC: "oocyte_orient.Sharpness",
    DECISION_TOPIC: "oocyte_orient.Decision", TRUTH_TOPIC: "oocyte_orient.Truth",
    CAMERA_TRUTH_TOPIC: "oocyte_orient.Truth", END_TOPIC: "oocyte_orient.SessionEnd",
    INTERRUPT_TOPIC: "oocyte_orient.Interrupt",
}
_PROTO_TOPICS = {IMAGE_TOPIC: CompressedImage, ANNOTATION_TOPIC: ImageAnnotations}
ZONA_RGBA, POLAR_BODY_RGBA = (0.1, 0.9, 0.2, 1.0), (1.0, 0.3, 0.1, 1.0)
POLAR_BODY_DIAMETER_PX = 24.0   # at the camera's full size (the mark's size; vision gives a centre)


@dataclass(frozen=True)
class FrameEncoding:
    """How camera frames are kept: `format` jpeg (lossy, small) or png (lossless), JPEG
    `quality`, `scale` (0 < s ≤ 1, INTER_AREA), and `every` (keep frames 0, N, 2N, ...)."""

    format: str = "jpeg"
    quality: int = 75
    scale: float = 0.5     # default: half size (648 × 483 of the 1296 × 966 camera), every frame
    every: int = 1

    def __post_init__(self) -> None:
        if self.format not in ("jpeg", "png"):
            raise ValueError(f"frame format must be jpeg or png, got {self.format!r}")
        if not 0.0 < self.scale <= 1.0:
            raise ValueError(f"frame scale must be in (0, 1], got {self.scale}")
        if self.every < 1 or not 1 <= self.quality <= 100:
            raise ValueError(f"frame every must be ≥ 1 and quality in 1..100, got {self.every}, {self.quality}")

    @property
    def lossless(self) -> bool:
        """Frames exactly as grabbed (vision can be re-run on them)."""
        return self.format == "png" and self.scale == 1.0 and self.every == 1

    def encode(self, image: np.ndarray) -> bytes:
        img = image
        if self.scale != 1.0:
            img = cv2.resize(img, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        if self.format == "jpeg":
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(self.quality)])
        else:
            ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError(f"cv2.imencode could not encode a {img.shape} {img.dtype} frame as {self.format}")
        return buf.tobytes()


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: non-finite floats become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    return value


def to_json(payload: Any) -> bytes:
    """Compact JSON bytes; NaN/inf become null, numpy values plain numbers, anything else its str()."""
    try:
        return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError):
        return json.dumps(_finite(payload), separators=(",", ":"), allow_nan=False, default=str).encode()


class RecordingCamera:
    """A camera wrapper that records every frame it hands on (and its truth, when it has one)."""

    def __init__(self, camera: Any, recorder: "Recorder") -> None:
        self.inner = camera
        self.recorder = recorder

    def grab(self) -> Frame:
        frame = self.inner.grab()
        self.recorder.frame(frame, clock_s=self.recorder.now())
        return frame

    def close(self) -> None:
        self.inner.close()


class Recorder:
    """Writes one session's MCAP file as it runs; also a RunObserver (on_state/estimate/decision/truth).

    The run's thread only queues what it saw (a tuple, about a microsecond); one writer
    thread, woken every `batch_s`, encodes (JSON, JPEG/PNG: cv2 lets go of the GIL) and
    writes in the order queued, so the file's messages come out the same from run to run.
    """

    def __init__(self, path: str | Path, *, metadata: dict[str, dict[str, Any]] | None = None,
                 frames: FrameEncoding | None = None, chunk_size: int = 256 * 1024, chunk_span_s: float = 0.5,
                 batch_s: float = 0.2, compression: CompressionType = CompressionType.ZSTD) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frames = frames or FrameEncoding()
        self.chunk_span_s = chunk_span_s
        self._file = CrashSafeFile(self.path)
        # no per-message index records: they are optional in MCAP, uncompressed, and would be a
        # third of a session's file; readers (mcap, Foxglove) seek by the chunk indexes
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression,  # type: ignore[arg-type]
                              index_types=IndexType.ALL & ~IndexType.MESSAGE)
        self._writer.start(profile=PROFILE, library="oocyte-orient rig.recorder")
        self._file.commit()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._last_ns: dict[int, int] = {}
        self._seq: dict[str, int] = {}
        self._frame_index = 0
        self._grabs = 0
        self._proto: dict[str, tuple[int, bytes]] = {}   # protobuf schema name → (id, FileDescriptorSet)
        # live views (orient/live.py): sink.publish(topic, (encoding, schema name, schema encoding, schema
        # data), log time ns, data) for each message as it is written, the file's bytes exactly
        self.sinks: list[Any] = []
        self.sink_errors: list[str] = []
        self._channel_info: dict[str, tuple[str, str, str, bytes]] = {}
        self._frame_t_s: float | None = None
        self._chunk_t_s: float | None = None
        self._chunk_wall = time.monotonic()
        self.clock: Any = None
        self.messages = 0
        self.port_count = 0   # port messages handed to the recorder (the run's thread), for /session/interrupt
        self.closed = False
        self.error: BaseException | None = None
        self.encode_s = 0.0   # the run's thread's time in this recorder (benchmarks)
        self.writer_s = 0.0   # the writer thread's busy time (benchmarks)
        self.batch_s = batch_s
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._drain, name=f"recorder:{self.path.name}", daemon=True)
        self._thread.start()
        for name, values in (metadata or {}).items():
            self.add_metadata(name, values)

    # --- the run's side: queue what happened ------------------------------------------

    def _put(self, item: tuple) -> None:
        if not self.closed:
            started = time.perf_counter()
            self._queue.put(item)
            self.encode_s += time.perf_counter() - started

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record; each value is stored as JSON text (a string in quotes)."""
        self._put(("meta", name, values))

    def log(self, topic: str, t_s: float, payload: Any) -> None:
        """One JSON message on `topic` at clock time `t_s` (payload: not changed after the call)."""
        self._put(("json", topic, float(t_s), payload))

    def tap(self, port: str, direction: str, data: bytes, t_s: float) -> None:
        """A SerialTransport tap: one message per write, per line/frame read, per discard."""
        self._put(("port", port, direction, bytes(data), float(t_s)))
        self.port_count += 1

    def frame(self, frame: Frame, clock_s: float | None = None) -> None:
        """One camera grab: its info, its truth when it has one, its image when this is a kept frame;
        `clock_s`, the rig's clock when the grab returned (it may be past the frame's own time)."""
        keep = self._grabs % self.frames.every == 0
        self._grabs += 1
        # the image is copied when kept (a camera may reuse its buffer before the writer gets to it)
        self._frame_t_s = frame.t_s
        self._put(("frame", frame.image.shape, frame.t_s, frame.truth, frame.image.copy() if keep else None,
                   clock_s))

    def annotate(self, zona: dict | None, polar_body: dict | None) -> None:
        """What vision saw on the last frame (image px at full size), drawn over it: /vision/annotations."""
        if self._frame_t_s is not None:
            self._put(("annotate", self._frame_t_s, zona, polar_body))

    def flush(self) -> None:
        """Close the open chunk and push everything queued so far to the file."""
        self._put(("flush",))
        self.sync()

    def sync(self) -> None:
        """Wait until the writer has handled everything queued so far."""
        if self._thread.is_alive():
            done = threading.Event()
            self._queue.put(("sync", done))
            self._wake.set()
            done.wait()

    def attach(self, rig: Any) -> None:
        """Tap every transport of `rig`, wrap its camera, and note its configuration as metadata."""
        self.clock = rig.clock
        for transport in rig.transports.values():
            transport.taps.append(self.tap)
        if rig.camera is not None and not isinstance(rig.camera, RecordingCamera):
            rig.camera = RecordingCamera(rig.camera, self)
        self.add_metadata("rig", rig_metadata(rig))

    def now(self) -> float:
        return 0.0 if self.clock is None else float(self.clock.now())

    # --- RunObserver ------------------------------------------------------------------

    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        self.log(STATE_TOPIC, t_s, {"state": state, "reason": reason})

    def on_estimate(self, t_s: float, estimate: dict) -> None:
        self.log(ESTIMATE_TOPIC, t_s, estimate)

    def on_decision(self, t_s: float, decision: dict) -> None:
        self.log(DECISION_TOPIC, t_s, decision)

    def on_truth(self, t_s: float, truth: dict) -> None:
        self.log(TRUTH_TOPIC, t_s, truth)

    # --- end ----------------------------------------------------------------------------

    def interrupt(self, signal_name: str, abort: bool = False) -> None:
        """A stop signal came (orient/recording/signals.py): when, and after how many port messages (replay
        stops there); `abort`: a second signal that cuts the safe stop short."""
        self.log(INTERRUPT_TOPIC, self.now(), {"signal": signal_name, "abort": abort, "t_s": self.now(),
                                               "port_messages": self.port_count, "frames": self._grabs})

    def close(self, summary: dict | None = None, *, interrupted: dict | None = None,
              complete: bool | None = None) -> None:
        """The /session/end record (`complete`: by default unless `interrupted`, {signal, aborted, ...}), then
        the MCAP summary."""
        if self.closed:
            return
        complete = interrupted is None if complete is None else complete
        self.log(END_TOPIC, self.now(), {"complete": complete, "interrupted": interrupted,
                                         "t_s": self.now(), "summary": summary})
        self._queue.put(("finish",))
        self._wake.set()
        self.closed = True
        self._thread.join()
        if self.error is not None:
            raise RuntimeError(f"recorder {self.path}: {self.error!r}") from self.error

    def abandon(self) -> None:
        """Stop as a crash would (tests): what was flushed stays, the open chunk and the summary are lost."""
        if not self.closed:
            self._queue.put(("abandon",))
            self._wake.set()
            self.closed = True
            self._thread.join()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the writer thread ----------------------------------------------------------------

    def _drain(self) -> None:
        """Every `batch_s` (or when woken by sync/close), write everything queued, in order."""
        while True:
            self._wake.wait(self.batch_s)
            self._wake.clear()
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if not self._handle(item):
                    return
            if time.monotonic() - self._chunk_wall >= self.chunk_span_s:  # a quiet spell: still on disk in time
                self._flush()

    def _handle(self, item: tuple) -> bool:
        """Write one queued item; False once the file is closed."""
        kind = item[0]
        started = time.perf_counter()
        try:
            if kind == "port":
                self._write_port(*item[1:])
            elif kind == "json":
                self._add(item[1], item[2], to_json(item[3]))
            elif kind == "frame":
                self._write_frame(*item[1:])
            elif kind == "annotate":
                self._write_annotations(*item[1:])
            elif kind == "meta":
                self._writer.add_metadata(item[1], {str(k): to_json(v).decode() for k, v in item[2].items()})
                self._file.commit()
            elif kind == "flush":
                self._flush()
            elif kind == "sync":
                item[1].set()
            elif kind == "finish":
                self._writer.finish()
                self._file.close(final=True)
                return False
            elif kind == "abandon":
                self._file.close()
                return False
        except BaseException as exc:  # noqa: BLE001 - kept, raised at close; the run goes on
            if self.error is None:
                self.error = exc
            if kind in ("finish", "abandon"):
                return False
        finally:
            self.writer_s += time.perf_counter() - started
        return True

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            if topic in _PROTO_TOPICS:
                cls = _PROTO_TOPICS[topic]
                name = cls.DESCRIPTOR.full_name
                if name not in self._proto:
                    data = build_file_descriptor_set(cls).SerializeToString()
                    self._proto[name] = (self._writer.register_schema(name, "protobuf", data), data)
                schema, data = self._proto[name]
                channel = self._writer.register_channel(topic, "protobuf", schema)
                self._channel_info[topic] = ("protobuf", name, "protobuf", data)
            else:
                schema_name = _TOPIC_SCHEMA.get(topic) or (
                    "oocyte_orient.PortMessage" if topic.startswith(PORT_PREFIX) else "oocyte_orient.Truth")
                text = json.dumps(_SCHEMAS[schema_name]).encode()
                schema = self._schemas.get(schema_name)
                if schema is None:
                    schema = self._writer.register_schema(schema_name, "jsonschema", text)
                    self._schemas[schema_name] = schema
                channel = self._writer.register_channel(topic, "json", schema)
                self._channel_info[topic] = ("json", schema_name, "jsonschema", text)
            self._channels[topic] = channel
        return channel

    def _publish(self, topic: str, ns: int, data: bytes) -> None:
        """Hand a written message to the live views; one that fails is noted and dropped (the file goes on)."""
        for sink in list(self.sinks):
            try:
                sink.publish(topic, self._channel_info[topic], ns, data)
            except Exception as exc:  # noqa: BLE001 - a live view must never break the recording
                self.sink_errors.append(f"{type(sink).__name__}: {type(exc).__name__}: {exc}")
                self.sinks.remove(sink)

    def _add(self, topic: str, t_s: float, data: bytes, sequence: int = 0) -> None:
        channel = self._channel(topic)
        ns = max(int(round(t_s * 1e9)), 0)
        last = self._last_ns.get(channel)
        if last is not None and ns <= last:
            ns = last + 1
        self._last_ns[channel] = ns
        self._writer.add_message(channel, log_time=ns, data=data, publish_time=ns, sequence=sequence)
        self._file.commit()   # a chunk the writer closed as it filled (else nothing is pending)
        if self.sinks:
            self._publish(topic, ns, data)
        self.messages += 1
        if self._chunk_t_s is None:
            self._chunk_t_s = t_s
        elif t_s - self._chunk_t_s >= self.chunk_span_s or time.monotonic() - self._chunk_wall >= self.chunk_span_s:
            self._flush()
            self._chunk_t_s = t_s

    def _flush(self) -> None:
        self._writer.flush()
        self._file.commit()
        self._chunk_wall = time.monotonic()

    def _write_port(self, port: str, direction: str, data: bytes, t_s: float) -> None:
        seq = self._seq.get(port, 0)
        self._seq[port] = seq + 1
        text = json.dumps(data.decode("latin-1"))
        payload = f'{{"port":"{port}","direction":"{direction}","seq":{seq},"t_s":{t_s!r},"data":{text}}}'
        self._add(PORT_PREFIX + port, t_s, payload.encode(), seq)

    def _write_frame(self, shape: tuple, t_s: float, truth: dict | None, image: np.ndarray | None,
                     clock_s: float | None = None) -> None:
        index = self._frame_index
        self._frame_index += 1
        h, w = shape[:2]
        info = {"index": index, "t_s": t_s, "width_px": int(w), "height_px": int(h), "image": image is not None,
                "scale": self.frames.scale, "format": self.frames.format}
        if clock_s is not None:
            info["clock_s"] = float(clock_s)
        self._add(FRAME_TOPIC, t_s, to_json(info), index)
        if truth is not None:
            self._add(CAMERA_TRUTH_TOPIC, t_s, to_json(truth), index)
        if image is not None:
            msg = CompressedImage(frame_id="camera", format=self.frames.format, data=self.frames.encode(image))
            msg.timestamp.seconds, msg.timestamp.nanos = _stamp(t_s)
            self._add(IMAGE_TOPIC, t_s, msg.SerializeToString(), index)


    def _write_annotations(self, t_s: float, zona: dict | None, polar_body: dict | None) -> None:
        """The zona ellipse (a closed line) and the polar body (a circle) at the recorded image's scale."""
        scale = self.frames.scale
        msg = ImageAnnotations()
        stamp = _stamp(t_s)
        if zona is not None and all(zona.get(k) is not None for k in ("cx_px", "cy_px", "a_px", "b_px")):
            ring = msg.points.add(type=PointsAnnotation.LINE_LOOP, thickness=2.0)
            ring.timestamp.seconds, ring.timestamp.nanos = stamp
            ring.outline_color.r, ring.outline_color.g, ring.outline_color.b, ring.outline_color.a = ZONA_RGBA
            t = math.radians(float(zona.get("angle_deg") or 0.0))
            for k in range(48):
                u = 2 * math.pi * k / 48
                x, y = float(zona["a_px"]) * math.cos(u), float(zona["b_px"]) * math.sin(u)
                point = ring.points.add()
                point.x = (float(zona["cx_px"]) + x * math.cos(t) - y * math.sin(t) + 0.5) * scale
                point.y = (float(zona["cy_px"]) + x * math.sin(t) + y * math.cos(t) + 0.5) * scale
        if polar_body is not None and polar_body.get("x_px") is not None:
            mark = msg.circles.add(diameter=POLAR_BODY_DIAMETER_PX * scale, thickness=2.0)
            mark.timestamp.seconds, mark.timestamp.nanos = stamp
            mark.position.x = (float(polar_body["x_px"]) + 0.5) * scale
            mark.position.y = (float(polar_body["y_px"]) + 0.5) * scale
            mark.outline_color.r, mark.outline_color.g, mark.outline_color.b, mark.outline_color.a = POLAR_BODY_RGBA
        self._add(ANNOTATION_TOPIC, t_s, msg.SerializeToString())


# a Footer record (opcode 0x02, 20 bytes: summary_start 0 = "no summary", summary_offset_start 0, crc 0) + magic
OPEN_FOOTER = b"\x02" + struct.pack("<QQQI", 20, 0, 0, 0) + b"\x89MCAP0\r\n"


class CrashSafeFile:
    """The MCAP writer's output stream: whole records, each batch put on disk in one write() call followed by
    `OPEN_FOOTER`, so that the file ends in a valid footer at every moment (a kill leaves a readable file).

    The writer writes whole records; `commit()` sends what it wrote since the last one (pwrite at the end of
    the data so far, over the previous open footer); `close(final=True)` writes the real end and trims.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pending = bytearray()
        self._offset = 0      # bytes of data (records) on disk; the open footer follows them

    def write(self, data: bytes) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        return self._offset + len(self._pending)

    def flush(self) -> None:
        """The writer's flush: kept for commit(), which knows the pending bytes end at a record boundary."""

    def commit(self, *, footer: bool = True) -> None:
        """What the writer wrote so far to disk in one write() call, with the open footer after it."""
        if not self._pending:
            return
        data = bytes(self._pending) + (OPEN_FOOTER if footer else b"")
        done = 0
        while done < len(data):   # one call in practice: a short write to a regular file means a full disk
            done += os.pwrite(self._fd, data[done:] if done else data, self._offset + done)
        self._offset += len(self._pending)
        self._pending.clear()

    def close(self, *, final: bool = False) -> None:
        """`final`: the writer has written its summary and footer: put them on disk, trim the open footer."""
        if self._fd < 0:
            return
        try:
            if final:
                self.commit(footer=False)
                os.ftruncate(self._fd, self._offset)
        finally:
            os.close(self._fd)
            self._fd = -1


def _stamp(t_s: float) -> tuple[int, int]:
    """(seconds, nanoseconds) of a clock time, as the foxglove protobuf Timestamp holds it."""
    seconds = math.floor(t_s)
    return int(seconds), min(int(round((t_s - seconds) * 1e9)), 999_999_999)


def rig_metadata(rig: Any) -> dict[str, Any]:
    """What a replay needs to rebuild the drivers: the configuration, the frames, the limits."""
    limits = rig.limits
    return {
        "config": asdict(rig.config),
        "frames": {name: {"origin_um": list(f.origin_um), "approach_dir": list(f.approach_dir),
                          **({} if f.axes is None else {"axes": [list(a) for a in f.axes]})}
                   for name, f in rig.frames.items()},
        "limits": {"indentation_ceiling_um": limits.indentation_ceiling_um,
                   "speed_ceiling_um_s": limits.speed_ceiling_um_s},
        "ports": sorted(rig.transports),
        "camera": type(getattr(rig.camera, "inner", rig.camera)).__name__,
    }

"""The camera interface the orchestrator grabs frames through, and its real backends.

`Camera.grab() -> Frame`: an 8-bit mono image (H × W), its time on the rig's clock, and
ground truth when (and only when) the frame comes from the emulator (`truth`, for
recordings and evaluation; the controller never reads it).

Backends here: `OpenCVCamera` (any `cv2.VideoCapture` source), `ImageFileCamera`
(serves image files, e.g. real microscope images), `BaslerCamera` (pypylon, optional
extra `basler`; pypylon can also drive Basler's own camera emulation), `SocketCamera`
(frames over a local socket, as `orient emulate` serves its emulated camera: the
real-rig code path on the emulated bench). The emulator
backend lives in `rig/emulated.py` (the one module that may import the emulator).
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, Sequence, runtime_checkable

import cv2
import numpy as np

from rig.clock import Clock, WallClock
from rig.errors import DeviceError, PortLost


@dataclass(frozen=True)
class Frame:
    """One camera frame: `image` uint8 H×W, `t_s` on the rig's clock, emulator `truth` or None."""

    image: np.ndarray
    t_s: float
    truth: dict | None = None


@runtime_checkable
class Camera(Protocol):
    """What the orchestrator needs of a camera."""

    def grab(self) -> Frame: ...

    def close(self) -> None: ...


class CameraError(DeviceError):
    """The camera could not be opened or stopped delivering frames."""


def to_mono8(image: np.ndarray) -> np.ndarray:
    """Any OpenCV/pypylon image as 8-bit mono (colour → grey, 16 bit → top 8 bits)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = cv2.convertScaleAbs(img)
    return np.ascontiguousarray(img)


class OpenCVCamera:
    """A `cv2.VideoCapture` source: a device index (0, 1, ...), a video file or a URL."""

    def __init__(self, source: int | str = 0, clock: Clock | None = None, width_px: int | None = None, height_px: int | None = None) -> None:
        self.source = source
        self.clock = clock or WallClock()
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            self._cap.release()
            raise PortLost(
                "cannot open the camera with OpenCV VideoCapture (is it connected, in use by another "
                "program, or is the index/path wrong?)",
                port=f"camera:{source}",
            )
        if width_px:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width_px)
        if height_px:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height_px)

    def grab(self) -> Frame:
        ok, img = self._cap.read()
        if not ok or img is None:
            raise CameraError("no frame from VideoCapture (end of stream or camera lost)", port=f"camera:{self.source}")
        return Frame(to_mono8(img), self.clock.now())

    def close(self) -> None:
        self._cap.release()


class ImageFileCamera:
    """Serves image files as frames, in order, at `fps` on the clock (loops if asked)."""

    def __init__(self, paths: Sequence[str | Path], clock: Clock | None = None, fps: float = 30.0, loop: bool = False) -> None:
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise CameraError("no image files given", port="camera:files")
        for p in self.paths:
            if not p.is_file():
                raise CameraError(f"image file not found: {p}", port="camera:files")
        self.clock = clock
        self.period_s = 1.0 / fps
        self.loop = loop
        self._i = 0

    def grab(self) -> Frame:
        if self._i >= len(self.paths):
            if not self.loop:
                raise CameraError("no more image files", port="camera:files")
            self._i = 0
        path = self.paths[self._i]
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CameraError(f"cannot read image file {path}", port="camera:files")
        if self.clock is not None:
            self.clock.sleep(self.period_s)
            t = self.clock.now()
        else:
            t = self._i * self.period_s
        self._i += 1
        return Frame(to_mono8(img), t)

    def close(self) -> None:
        pass


class BaslerCamera:
    """A Basler camera through pypylon (optional extra `basler`), imported only when used.

    With `PYLON_CAMEMU=1` in the environment pypylon offers Basler's emulated cameras,
    so this backend can be exercised without hardware.
    """

    def __init__(self, serial: str | None = None, clock: Clock | None = None, timeout_ms: int = 1000) -> None:
        try:
            from pypylon import pylon  # type: ignore[import-not-found]
        except ImportError as exc:
            raise CameraError("pypylon is not installed: pip install 'oocyte-orient[basler]'", port="camera:basler") from exc
        self._pylon = pylon
        self.clock = clock or WallClock()
        self.timeout_ms = timeout_ms
        factory = pylon.TlFactory.GetInstance()
        devices = factory.EnumerateDevices()
        if serial is not None:
            devices = [d for d in devices if d.GetSerialNumber() == serial]
        if not devices:
            raise PortLost(f"no Basler camera found{f' with serial {serial}' if serial else ''}", port="camera:basler")
        self._cam = pylon.InstantCamera(factory.CreateDevice(devices[0]))
        self._cam.Open()
        try:
            self._cam.PixelFormat.SetValue("Mono8")
        except Exception:  # emulated or fixed-format cameras
            pass
        self._cam.StartGrabbing(pylon.GrabStrategy_LatestImageOnly)
        self.port = f"camera:basler:{devices[0].GetSerialNumber()}"

    def grab(self) -> Frame:
        res = self._cam.RetrieveResult(self.timeout_ms, self._pylon.TimeoutHandling_ThrowException)
        try:
            if not res.GrabSucceeded():
                raise CameraError(f"grab failed: {res.ErrorCode} {res.ErrorDescription}", port=self.port)
            img = to_mono8(res.Array)
        finally:
            res.Release()
        return Frame(img, self.clock.now())

    def close(self) -> None:
        try:
            self._cam.StopGrabbing()
        finally:
            self._cam.Close()


class SocketCamera:
    """Frames from a frame server on a Unix socket (`orient emulate` serves one at LINK_DIR/camera).

    Each grab writes `G` and reads a 20-byte header (b"OFR1", height, width, t_s as
    `struct "<4sIId"`) and the 8-bit mono image; the frame's time is the rig's clock's, as
    for any real camera. A server that is gone or answers nonsense is a CameraError."""

    HEADER = struct.Struct("<4sIId")

    def __init__(self, path: str, clock: Clock | None = None, timeout_s: float = 5.0) -> None:
        self.path = path
        self.port = f"camera:socket:{path}"
        self.clock = clock or WallClock()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout_s)
        try:
            self._sock.connect(path)
        except OSError as exc:
            self._sock.close()
            raise PortLost(f"cannot connect to the frame server at {path!r}: {exc.strerror or exc} "
                           "(is `orient emulate --link-dir DIR` running?)", port=self.port) from exc

    def _read(self, n: int) -> bytes:
        chunks, got = [], 0
        while got < n:
            chunk = self._sock.recv(min(n - got, 1 << 20))
            if not chunk:
                raise CameraError(f"the frame server closed the connection ({got} of {n} bytes)", port=self.port)
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def grab(self) -> Frame:
        try:
            self._sock.sendall(b"G")
            magic, h, w, _t_s = self.HEADER.unpack(self._read(self.HEADER.size))
            if magic != b"OFR1" or not (0 < h <= 16384 and 0 < w <= 16384):
                raise CameraError(f"not a frame header: {magic!r} {h}x{w}", port=self.port)
            image = np.frombuffer(self._read(h * w), np.uint8).reshape(h, w)
        except OSError as exc:
            raise CameraError(f"frame server lost: {exc}", port=self.port) from exc
        return Frame(image, self.clock.now())

    def close(self) -> None:
        self._sock.close()


CAMERA_KINDS = ("opencv", "files", "basler", "socket")
"""The camera backends `open_camera` opens (a rig file's `[camera] backend`; `emulated` is the emulated bench's)."""


def open_camera(spec: str, clock: Clock | None = None) -> Any:
    """A camera from a short spec: `opencv:0`, `opencv:video.avi`, `files:a.png,b.png`, `basler[:serial]`,
    `socket:PATH` (a frame server, e.g. `orient emulate`'s LINK_DIR/camera)."""
    kind, _, arg = spec.partition(":")
    if kind == "opencv":
        return OpenCVCamera(int(arg) if arg.isdigit() else (arg or 0), clock=clock)
    if kind == "files":
        return ImageFileCamera([p for p in arg.split(",") if p], clock=clock)
    if kind == "basler":
        return BaslerCamera(arg or None, clock=clock)
    if kind == "socket":
        return SocketCamera(arg, clock=clock)
    raise ValueError(f"unknown camera spec {spec!r} (opencv:N, files:a.png,b.png, basler[:serial], socket:PATH)")


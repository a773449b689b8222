"""The live view of a session (`orient run --live [PORT]`): the recording, served as it is written (issue 24).

    view = LiveView(port=8765)               # the Foxglove SDK's WebSocket server, on 127.0.0.1
    recorder.sinks.append(view)              # every message the recorder writes goes out too
    ... run ...
    view.close()

Each message the recorder (rig/recorder.py) writes to the MCAP file goes out on the
same topic, with the same encoding, schema and bytes, so Foxglove shows a live session
as it shows its recording: the camera (`/camera/image`) with the zona and polar body
vision saw drawn over it (`/vision/annotations`), the state (`/orchestrator/state`), the
orientation error and d' (`/control/decision`), the indentation (`/truth` on the
emulated bench). docs/foxglove_layout.json arranges those panels, live or recorded.

Read-only: the server advertises no capability (no client publishing, services,
parameters or playback control), so no client can send anything to the rig. It
listens on 127.0.0.1 unless another address is named. `foxglove-sdk` is the optional
extra `live` (`pip install -e '.[live]'`).
"""

from __future__ import annotations

import time
from typing import Any

DEFAULT_PORT = 8765
# How long the server stays up after the session's last message, so that what it still holds queued for a
# client (the run's last decisions and states, behind a backlog of frames) reaches it: stopping the server
# drops a client's queue, and the SDK has no call that waits for it to drain.
LINGER_S = 1.0
LAYOUT = "docs/foxglove_layout.json"


class LiveViewError(RuntimeError):
    """The live view cannot start (the SDK is missing, or the address cannot be bound); says which."""


class LiveView:
    """A read-only Foxglove WebSocket server fed by the recorder (a sink of `rig.recorder.Recorder`)."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", name: str = "oocyte-orient") -> None:
        try:
            import foxglove
        except ImportError as exc:
            raise LiveViewError("the live view needs the Foxglove SDK: pip install 'oocyte-orient[live]' "
                                "(foxglove-sdk)") from exc
        self._foxglove = foxglove
        self.host = host
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                capabilities=[])
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error kinds for a bind failure
            raise LiveViewError(f"cannot serve the live view on {host}:{port}: {exc}") from exc
        self.port = int(self.server.port)
        self.channels: dict[str, Any] = {}
        self.published = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, info: tuple[str, str, str, bytes], log_time_ns: int, data: bytes) -> None:
        """One message as the recorder wrote it: (encoding, schema name, schema encoding, schema data)."""
        channel = self.channels.get(topic)
        if channel is None:
            encoding, schema_name, schema_encoding, schema_data = info
            schema = self._foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            channel = self._foxglove.Channel(topic, schema=schema, message_encoding=encoding, context=self.context)
            self.channels[topic] = channel
        channel.log(data, log_time=log_time_ns)
        self.published += 1

    def close(self) -> None:
        if self.published:
            time.sleep(LINGER_S)
        self.server.stop()

"""The live view (issue 24): `orient run --live PORT` serves the session through the Foxglove SDK's WebSocket
server while it runs, with the recording's topics and schemas; read-only, on 127.0.0.1.

A real `orient run` subprocess and a real WebSocket client (the `websockets` library,
speaking the Foxglove WebSocket protocol, subprotocol foxglove.sdk.v1) that subscribes to the camera, the drawn
estimates, the states and the control decisions, and receives them as the run goes.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove", reason="the live view needs the 'live' extra (foxglove-sdk)")
from websockets.exceptions import ConnectionClosed  # noqa: E402
from websockets.sync.client import connect  # noqa: E402
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage  # noqa: E402
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations  # noqa: E402

from rig.replay import read_recording  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WANTED = ("/camera/image", "/vision/annotations", "/control/decision", "/orchestrator/state")


def _url(proc: subprocess.Popen) -> str:
    for line in proc.stderr:
        if line.startswith("live view: "):
            return line.split()[2]
    raise AssertionError("orient run never said where the live view is")


def resubscribe_the_quiet(ws, quiet: dict[int, tuple[int, int]], subscribed: dict[int, str]) -> None:
    """Subscribe again to a channel that has sent nothing while 50 messages of the others came, as a robust
    client does: foxglove-sdk 0.30.3 loses a subscription now and then when it races the channel's
    registration (about 1 run in 5 under load here: one topic gets none at all; the SDK's PR #533 is of
    the same kind)."""
    for sub, (channel, since) in list(quiet.items()):
        if since < 50:
            quiet[sub] = (channel, since + 1)
            continue
        del quiet[sub]
        subscribed[len(subscribed) + 1] = subscribed[sub]
        ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [sub]}))
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": len(subscribed), "channelId": channel}]}))
        quiet[len(subscribed)] = (channel, 0)


@pytest.mark.slow
def test_a_client_receives_frames_and_decisions_live(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "orient", "run", "--seed", "1", "--live", "0", "--record",
                             str(path)], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        url = _url(proc)
        assert url.startswith("ws://127.0.0.1:")
        got: dict[str, list[bytes]] = {}
        advertised: dict[int, dict] = {}
        subscribed: dict[int, str] = {}
        said: list[dict] = []   # the server's other messages (status), for the failure's message
        quiet: dict[int, tuple[int, int]] = {}   # subscription id -> (channel id, data messages since)
        with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline and not all(len(got.get(t, [])) >= 2 for t in WANTED):
                try:
                    raw = ws.recv(timeout=5)
                except TimeoutError:
                    continue
                except ConnectionClosed:   # the run ended: judge what arrived (below)
                    break
                if isinstance(raw, str):
                    msg = json.loads(raw)
                    if msg["op"] == "serverInfo":
                        assert msg["capabilities"] == [], "the live view must be read-only"
                    elif msg["op"] != "advertise":
                        said.append(msg)
                    else:
                        subs = []
                        for ch in msg["channels"]:
                            advertised[ch["id"]] = ch
                            if ch["topic"] in WANTED:
                                subscribed[len(subscribed) + 1] = ch["topic"]
                                subs.append({"id": len(subscribed), "channelId": ch["id"]})
                                quiet[len(subscribed)] = (ch["id"], 0)
                        if subs:
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif raw[0] == 0x01:   # message data: subscription id, log time, payload
                    sub, _log_ns = struct.unpack_from("<IQ", raw, 1)
                    got.setdefault(subscribed[sub], []).append(raw[13:])
                    quiet.pop(sub, None)
                    resubscribe_the_quiet(ws, quiet, subscribed)
    finally:
        proc.wait(timeout=300)
    assert proc.returncode in (0, 1), proc.stderr.read()
    for topic in WANTED:
        assert len(got.get(topic, [])) >= 2, f"no live messages on {topic}: " + \
            ", ".join(f"{t} {len(v)}" for t, v in sorted(got.items())) + \
            f"; subscribed {subscribed}; server said {said}; advertised {sorted(c['topic'] for c in advertised.values())}"
    image = CompressedImage()
    image.ParseFromString(got["/camera/image"][0])
    assert image.format == "jpeg" and image.data[:2] == b"\xff\xd8"
    marks = ImageAnnotations()
    marks.ParseFromString(got["/vision/annotations"][-1])
    assert marks.points or marks.circles
    decision = json.loads(got["/control/decision"][0])
    assert {"error_rad", "d_prime_um"} <= set(decision)
    rec = read_recording(path)              # the same topics and schemas as the file
    by_topic = {ch["topic"]: ch for ch in advertised.values()}
    for topic in WANTED:
        assert by_topic[topic]["schemaName"] == rec.schemas[topic]
    recorded = [m.data for m in rec.messages if m.topic == "/control/decision"]
    assert got["/control/decision"][0] in recorded


def test_the_shipped_layout_names_the_recorded_topics() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    text = json.dumps(layout)
    for topic in WANTED + ("/truth",):
        assert topic in text

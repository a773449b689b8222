"""The session recorder (issue 7) on real MCAP files: channels, metadata, times, determinism, crash safety."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from recording_cases import REFERENCE_FRAMES, TruthVision
from rig.emulated import open_emulated_rig
from rig.recorder import FrameEncoding, Recorder
from rig.replay import RecordingError, metadata_json, read_recording

PORTS = ("stage", "holding", "injection", "pump")
CHANNELS = {f"/ports/{p}" for p in PORTS} | {"/camera/frame", "/camera/image", "/truth/camera",
                                               "/orchestrator/state", "/vision/estimate", "/vision/image_estimate",
                                               "/control/decision", "/truth", "/session/end"}


def record(path: Path, seed: int = 6, **kwargs) -> dict:
    from orient.recording import record_emulated

    kwargs.setdefault("frames", REFERENCE_FRAMES)
    return record_emulated(path, seed, controller=kwargs.pop("controller", "lqr"), target_rad=math.pi / 2,
                           estimator=TruthVision, **kwargs)


@pytest.fixture(scope="module")
def lqr_run(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rec") / "lqr.mcap"
    return path, record(path)


def test_a_run_opens_with_the_mcap_library_and_has_every_channel_and_the_metadata(lqr_run) -> None:
    path, summary = lqr_run
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary_section = reader.get_summary()
        topics = {c.topic: c for c in summary_section.channels.values()}
        schemas = summary_section.schemas
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert CHANNELS <= set(topics), CHANNELS - set(topics)
    image = topics["/camera/image"]
    assert image.message_encoding == "protobuf" and schemas[image.schema_id].name == "foxglove.CompressedImage"
    assert all(topics[t].message_encoding == "json" and schemas[topics[t].schema_id].encoding == "jsonschema"
               for t in CHANNELS - {"/camera/image"})
    session = {k: json.loads(v) for k, v in metadata["session"].items()}
    assert session["seed"] == 6 and session["controller"] == "lqr"
    assert {"kp_um2_per_rad", "kd_um2_s_per_rad"} <= set(session["gains"])
    assert "software_version" in session and "scenario" in session
    assert json.loads(metadata["rig"]["config"])["injection"]["baudrate"] == 38400
    assert summary["recording_messages"] > 1000
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:   # the frames decode as foxglove.CompressedImage, and as images
        import cv2
        import numpy as np

        images = [d for _, _, _, d in make_reader(f, decoder_factories=[DecoderFactory()])
                  .iter_decoded_messages(topics=["/camera/image"])]
    assert images and all(i.format == "jpeg" for i in images)
    assert cv2.imdecode(np.frombuffer(images[0].data, np.uint8), cv2.IMREAD_GRAYSCALE).ndim == 2


def test_port_messages_hold_every_byte_with_port_direction_and_sequence(tmp_path: Path) -> None:
    seen: list[tuple[str, str, bytes]] = []
    path = tmp_path / "wire.mcap"
    with open_emulated_rig(3) as bench, Recorder(path) as recorder:
        recorder.attach(bench.rig)
        for t in bench.rig.transports.values():
            t.taps.append(lambda port, d, data, t_s: seen.append((port, d, data)))
        bench.rig.initialise()
        bench.rig.stage.move_by(10.0, -5.0)
        bench.rig.camera.grab()
    rec = read_recording(path)
    assert not rec.truncated and rec.complete
    got = []
    seqs: dict[str, list[int]] = {}
    for m in rec.messages:
        if m.topic.startswith("/ports/"):
            p = m.json()
            assert m.topic == f"/ports/{p['port']}" and p["direction"] in ("tx", "rx", "discard")
            got.append((p["port"], p["direction"], p["data"].encode("latin-1")))
            seqs.setdefault(p["port"], []).append(p["seq"])
    assert got == seen and len(got) > 20
    assert all(s == list(range(len(s))) for s in seqs.values()) and set(seqs) == set(PORTS)
    assert len(rec.topic("/camera/image")) == 1


def test_log_times_are_strictly_increasing_per_channel(lqr_run) -> None:
    rec = read_recording(lqr_run[0])
    last: dict[str, int] = {}
    for m in rec.messages:
        assert m.log_time_ns > last.get(m.topic, -1), m.topic
        last[m.topic] = m.log_time_ns


def test_two_runs_of_the_same_seed_give_the_same_messages(lqr_run, tmp_path: Path) -> None:
    def messages(path: Path) -> list[tuple[str, int, bytes]]:
        return [(m.topic, m.log_time_ns, m.data) for m in read_recording(path).messages]

    again = tmp_path / "again.mcap"
    record(again)
    a, b = messages(lqr_run[0]), messages(again)
    assert len(a) > 1000 and a == b
    assert metadata_json(read_recording(again), "session")["wall_time_utc"]   # the wall time: metadata only


def test_a_crash_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    recorder = Recorder(path)
    for i in range(400):  # 4 s of a port's traffic, then the process dies (no summary, no footer)
        recorder.tap("stage", "tx" if i % 2 == 0 else "rx", b"P\r" if i % 2 == 0 else b"1,2,0\r", i * 0.01)
    recorder.abandon()
    rec = read_recording(path)
    assert rec.truncated and not rec.complete and "footer" in rec.problem
    times = [json.loads(m.data)["t_s"] for m in rec.messages]
    assert times == [i * 0.01 for i in range(len(times))]
    assert times[-1] >= 3.99 - 1.0


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8, 0.999])
def test_a_file_cut_anywhere_reads_up_to_the_cut(lqr_run, tmp_path: Path, fraction: float) -> None:
    data = lqr_run[0].read_bytes()
    full = read_recording(lqr_run[0]).messages
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    rec = read_recording(cut)
    assert rec.truncated and rec.problem
    assert 0 < len(rec.messages) <= len(full)
    assert [(m.topic, m.log_time_ns, m.data) for m in rec.messages] == \
        [(m.topic, m.log_time_ns, m.data) for m in full[: len(rec.messages)]]
    assert metadata_json(rec, "session")["seed"] == 6


@pytest.mark.parametrize("content", [b"", b"not a recording at all", b"\x89MCAP0\r\n\x05\xff\xff\xff\xff"])
def test_an_unreadable_file_is_a_clear_error_naming_it(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    try:
        rec = read_recording(path)
    except RecordingError as exc:
        assert str(path) in str(exc)
    else:  # magic then a cut record: read as a truncated, empty recording
        assert rec.truncated and not rec.messages and rec.problem
    with pytest.raises(RecordingError, match="missing.mcap"):
        read_recording(tmp_path / "missing.mcap")


def test_frame_encoding_choices() -> None:
    import numpy as np

    img = (np.arange(200 * 300) % 251).astype(np.uint8).reshape(200, 300)
    assert FrameEncoding(format="png", scale=1.0).lossless and not REFERENCE_FRAMES.lossless
    import cv2

    png = cv2.imdecode(np.frombuffer(FrameEncoding(format="png", scale=1.0).encode(img), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert (png == img).all()
    small = cv2.imdecode(np.frombuffer(REFERENCE_FRAMES.encode(img), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert small.shape == (50, 75)
    with pytest.raises(ValueError):
        FrameEncoding(scale=0.0)


def model_missing() -> str | None:
    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        return f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})"
    return None


def orient_run(cwd: Path, *args: str) -> tuple[int, dict]:
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "orient", "run", "--seed", "6", "--json", *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    return p.returncode, json.loads(p.stdout)


def test_orient_run_records_to_sessions_by_default(tmp_path: Path) -> None:
    code, summary = orient_run(tmp_path)
    files = list((tmp_path / "sessions").glob("*.mcap"))
    assert len(files) == 1 and summary["recording"] == str(files[0])
    with open(files[0], "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        names = {m.name for m in reader.iter_metadata()}
    assert {"session", "rig"} <= names and {"/orchestrator/state", "/session/end"} <= topics
    rec = read_recording(files[0])
    assert rec.complete and metadata_json(rec, "session")["seed"] == 6
    assert rec.end_summary()["fault"] == summary["fault"]
    why = model_missing()
    if why:
        assert summary["fault"].startswith("vision") and code == 3
        pytest.skip(f"the closed loop needs vision: {why}; the fault run's recording was checked")
    assert CHANNELS <= topics, CHANNELS - topics


def test_record_and_no_record_choose_the_entry_points(tmp_path: Path) -> None:
    import argparse

    from orient.orchestrator import run_emulated
    from orient.recording.cli import add_record_arguments, recording_entry_points, session_path

    parser = argparse.ArgumentParser()
    add_record_arguments(parser)
    assert recording_entry_points(parser.parse_args(["--no-record"]))[0] is run_emulated
    assert recording_entry_points(parser.parse_args([]))[0] is not run_emulated
    mine = tmp_path / "deep" / "mine.mcap"
    assert session_path(parser.parse_args(["--record", str(mine)]), 6, "lqr") == mine
    default = session_path(parser.parse_args([]), 6, "pid")
    assert default.parent == Path.cwd() / "sessions" and default.name.endswith("_seed6_pid.mcap")
    with pytest.raises(SystemExit):
        parser.parse_args(["--record", "x.mcap", "--no-record"])

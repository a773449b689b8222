"""The run's settings as data (orient/orchestrator/settings.py): frozen, validated, whole in and out."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from orient.orchestrator.context import RunContext, RunState
from orient.orchestrator.settings import OLD_NAMES, SECTIONS, RunSettings, SettingsError, from_old_context
from orient.recording.replay_run import recorded_settings


def test_settings_go_out_and_come_back_whole() -> None:
    s = RunSettings().with_overrides(["search.gain=3.5", "turn_check.enabled=false", "search.directions=[1, -1]",
                                      "cycle.glitch_back_rad=none", "search.acceleration_ac=none"])
    doc = json.loads(json.dumps(s.to_dict()))
    assert RunSettings.from_dict(doc) == s
    assert s.search.gain == 3.5 and s.turn_check.enabled is False and s.search.directions == (1, -1)
    assert s.cycle.glitch_back_rad is None and s.search.acceleration_ac is None
    assert RunSettings() == RunSettings.from_dict({})


def test_settings_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunSettings().search.gain = 3.0  # type: ignore[misc]


@pytest.mark.parametrize("assignment, named", [
    ("search.gainn=2", "search.gainn"), ("serch.gain=2", "'serch'"), ("search.gain=abc", "search.gain"),
    ("search.gain=-1", "allowed range"), ("cycle.max_cycles=2.5", "whole number"),
    ("turn_check.enabled=1", "true or false"), ("gain=2", "section.name=value"),
])
def test_a_bad_override_names_the_key_or_the_value(assignment: str, named: str) -> None:
    with pytest.raises(SettingsError, match=named.replace(".", r"\.").replace("(", r"\(")):
        RunSettings().with_overrides([assignment])


def test_settings_from_toml_and_a_bad_file_named(tmp_path: Path) -> None:
    good = tmp_path / "s.toml"
    good.write_text("[search]\ngain = 2.5\n\n[settle]\nframes = 5\n")
    s = RunSettings.from_toml(good)
    assert s.search.gain == 2.5 and s.settle.frames == 5 and s.cycle == RunSettings().cycle
    bad = tmp_path / "bad.toml"
    bad.write_text("[search]\ngain = 'fast'\n")
    with pytest.raises(SettingsError, match=r"bad\.toml: search\.gain"):
        RunSettings.from_toml(bad)


def test_a_recording_s_settings_replay_whole_and_old_ones_map_to_the_new_names() -> None:
    s = RunSettings().with_overrides(["cycle.max_cycles=4"])
    assert recorded_settings({"settings": s.to_dict()}) == (s, "recorded")
    assert recorded_settings({"context": {"max_cycles": 4}})[0] == s      # the references of before issue 18
    assert recorded_settings({})[1] == "not recorded: today's defaults"
    with pytest.raises(SettingsError, match="measured_contour"):
        from_old_context({"measured_contour": True})                    # removed: said so
    for old, new in OLD_NAMES.items():
        section, name = new.split(".")
        assert name in {f.name for f in dataclasses.fields(SECTIONS[section])}, (old, new)


def test_the_run_context_is_wiring_settings_and_state_only() -> None:
    assert len(dataclasses.fields(RunContext)) <= 30
    assert len(dataclasses.fields(RunState)) <= 30
    ctx = RunContext(None, None, None, 0.0, settings=RunSettings().with_overrides(["search.directions=[1, -1]"]))
    assert ctx.state.search.directions == (1, -1)     # the run's order starts from the settings'


def test_orient_run_takes_settings_and_refuses_a_bad_one(tmp_path: Path) -> None:
    bad = subprocess.run([sys.executable, "-m", "orient", "run", "--seed", "6", "--no-record", "--json",
                          "--set", "search.gainn=2"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "search.gainn" in bad.stderr and bad.stdout == ""


def test_a_recording_holds_the_settings_whole_and_replays_under_them(tmp_path: Path) -> None:
    from recording_cases import record_case

    from orient.recording import replay
    from rig.replay import metadata_json, read_recording

    path = tmp_path / "pid.mcap"
    record_case("pid_seed5", path)
    meta = metadata_json(read_recording(path), "session")
    assert meta["settings"] == RunSettings().with_overrides(["cycle.max_cycles=4"]).to_dict()
    assert meta["software_version"] and "git_commit" in meta
    verdict = replay(path)
    assert verdict["identical"] and verdict["settings"] == "recorded"


def test_the_controller_s_clip_comes_down_to_the_rig_s_ceiling_the_lower_wins() -> None:
    from orient.orchestrator.api import clipped_to_rig
    from orient.orchestrator.tuning import RUN_PARAMETERS
    from types import SimpleNamespace

    assert clipped_to_rig(RUN_PARAMETERS, SimpleNamespace(limits=SimpleNamespace(indentation_ceiling_um=5.0))) \
        is RUN_PARAMETERS                                                 # the rig's 5 µm: the run's 3.5 µm stays
    lower = clipped_to_rig(RUN_PARAMETERS, SimpleNamespace(limits=SimpleNamespace(indentation_ceiling_um=2.0)))
    assert lower.limits.ceiling_um == 2.0 and lower.lqr == RUN_PARAMETERS.lqr
    assert clipped_to_rig(RUN_PARAMETERS, SimpleNamespace()) is RUN_PARAMETERS   # a rig without limits


def test_the_ceilings_are_written_once_the_rig_s_safety_one_and_the_controller_s_clip_below_it() -> None:
    from orient.orchestrator.tuning import CEILING_UM, RUN_PARAMETERS
    from orient.parameters import DEFAULT, IndentationLimits
    from rig.config import INDENTATION_CEILING_UM, SafetyConfig, load_rig_config
    from rig.safety import SafetyLimits

    assert SafetyConfig().indentation_ceiling_um == IndentationLimits().ceiling_um == INDENTATION_CEILING_UM
    assert DEFAULT.limits.ceiling_um == INDENTATION_CEILING_UM
    assert RUN_PARAMETERS.limits.ceiling_um == CEILING_UM < INDENTATION_CEILING_UM
    for toml in ("docs/rig.emulated.toml", "docs/rig.example.toml"):   # the shipped configurations say the same
        cfg = load_rig_config(Path(__file__).resolve().parents[1] / toml)
        assert SafetyLimits.from_config(cfg).indentation_ceiling_um == INDENTATION_CEILING_UM


def test_on_a_rig_with_a_low_ceiling_the_controller_asks_no_more_than_it() -> None:
    from orient.orchestrator import run_on_rig
    from rig.emulated import TruthVision, open_emulated_rig

    with open_emulated_rig(6) as bench:
        bench.rig.limits.indentation_ceiling_um = 2.5
        s = run_on_rig(bench.rig, estimator=TruthVision(bench), truth_probe=bench.truth)
    assert s["gains"]["ceiling_um"] == 2.5 and s["max_deformation_um"] <= 2.5
    assert not any("ceiling" in str(r) for r in s["safety_refusals"])


def test_the_vision_models_are_settings_shared_per_process_and_a_missing_one_is_named() -> None:
    """`vision.detector_model` / `vision.centre_model` choose the run's models (a file of orient/models or a path);
    each is loaded once per process and shared; a run on a file that is not there ends in a fault naming it."""
    import torch

    from orient.experiment.harness import _estimator
    from orient.orchestrator import run_emulated
    from orient.vision.detector import load_model
    from orient.vision.models import model_path

    shipped, again = _estimator(), _estimator()
    assert shipped is not again and shipped.mapper.model is again.mapper.model       # fresh pipelines, one model
    assert shipped.centre_model is not None
    other = _estimator(RunSettings().with_overrides(["vision.detector_model=polar_body_cnn_schematic.pt",
                                                      "vision.centre_model=none"]))
    want = load_model(model_path("polar_body_cnn_schematic.pt"))[0].state_dict()
    got = other.mapper.model.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want) and other.centre_model is None
    summary = run_emulated(6, settings=RunSettings().with_overrides(["vision.detector_model=no_such_model.pt"]))
    assert not summary["reached"] and "no_such_model.pt" in summary["fault"] and "vision" in summary["fault"]

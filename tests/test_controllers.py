"""Eqs. (9)–(16), (19): LQR gains against control.lqr and the Riccati equation, the update laws,
the ceiling and anti-windup, and `orient gains`."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from orient.cli import main
from orient.control import (LqrController, NoUpdateController, PidController, default_gains, lqr_gains,
                            make_controller)
from orient.control.lqr import nominal_torque_coefficient_un_per_um
from orient.model.plant import LumpedPlant
from orient.parameters import (DEFAULT, PAPER_KD_UM2_S_PER_DEG, PAPER_KP_UM2_PER_DEG, IndentationLimits,
                               PidGains)

DEG = math.pi / 180.0
DT = DEFAULT.step.dt_s
STEP = DEFAULT.step.step_rad


# --- gains ------------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(st.floats(1e-2, 1e3), st.floats(1e-2, 1e2), st.floats(1e-3, 1.0), st.floats(1e-3, 10.0))
def test_lqr_gains_solve_eq16_and_are_stable(w1: float, w2: float, tau: float, g: float) -> None:
    plant = LumpedPlant(tau, g)
    gains = lqr_gains(plant, w1, w2)
    A, B = plant.A, plant.B
    P = scipy.linalg.solve_continuous_are(A, B, w1 * np.eye(2), np.array([[w2]]))
    K = (B.T @ P / w2).ravel()                                              # eq. (15)
    assert [gains.kp_um2_per_rad, gains.kd_um2_s_per_rad] == pytest.approx(K, rel=1e-6)
    residual = P @ A + A.T @ P - P @ B @ B.T @ P / w2 + w1 * np.eye(2)      # eq. (16)
    assert np.abs(residual).max() <= 1e-6 * max(1.0, np.abs(P).max(), w1)
    poles = np.linalg.eigvals(A - B @ K.reshape(1, 2))
    assert np.all(poles.real < 0) and gains.stable
    assert sorted(p.real for p in gains.closed_loop_poles) == pytest.approx(sorted(poles.real), rel=1e-6)
    assert gains.kp_um2_per_rad == pytest.approx(math.sqrt(w1 / w2), rel=1e-6)   # exact for this A, B


def test_gains_equal_control_lqr_and_the_paper_per_degree() -> None:
    gains = default_gains()
    plant = LumpedPlant.from_parameters(DEFAULT.plant)
    K, _, _ = control.lqr(plant.state_space(), DEFAULT.lqr.w1 * np.eye(2), DEFAULT.lqr.w2)
    assert [gains.kp_um2_per_rad, gains.kd_um2_s_per_rad] == pytest.approx(np.ravel(K))
    assert gains.kp_um2_per_deg == pytest.approx(PAPER_KP_UM2_PER_DEG, rel=0.02)
    assert gains.kd_um2_s_per_deg == pytest.approx(PAPER_KD_UM2_S_PER_DEG, rel=0.02)


@settings(max_examples=30, deadline=None)
@given(st.floats(1e-2, 1e3), st.floats(1e-2, 1e2), st.floats(1e-3, 1.0), st.floats(1e-3, 10.0))
def test_gains_are_control_lqrs_to_the_bit(w1: float, w2: float, tau: float, g: float) -> None:
    """lqr_gains computes control.lqr's scipy method without importing python-control: the same K, P and poles,
    bit for bit (a run's commands, and so the reference recordings, depend on them)."""
    plant = LumpedPlant(tau, g)
    gains = lqr_gains(plant, w1, w2)
    K, P, E = control.lqr(plant.A, plant.B, w1 * np.eye(2), np.array([[w2]]), method="scipy")
    assert (gains.kp_um2_per_rad, gains.kd_um2_s_per_rad) == (float(K[0, 0]), float(K[0, 1]))
    assert np.array_equal(gains.riccati, P)
    assert gains.closed_loop_poles == tuple(complex(p) for p in E)


def test_a_controller_is_made_without_importing_python_control() -> None:
    """python-control takes 1.5–3 s to import (scipy.signal, matplotlib): no process pays it to make a controller."""
    import subprocess
    import sys

    code = ("import sys; from orient.control import make_controller; import orient.cli; orient.cli.build_parser(); "
            "[make_controller(k) for k in ('lqr', 'pid', 'none')]; "
            "print(sorted(m for m in ('control', 'matplotlib', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_k_moves_with_the_weights() -> None:
    plant = LumpedPlant.from_parameters(DEFAULT.plant)
    base = lqr_gains(plant, 20.0, 1.0)
    more_w1 = lqr_gains(plant, 80.0, 1.0)
    more_w2 = lqr_gains(plant, 20.0, 4.0)
    assert more_w1.kp_um2_per_rad == pytest.approx(2 * base.kp_um2_per_rad)
    assert more_w1.kd_um2_s_per_rad > base.kd_um2_s_per_rad > more_w2.kd_um2_s_per_rad
    assert lqr_gains(plant, 40.0, 2.0).kp_um2_per_rad == pytest.approx(base.kp_um2_per_rad)  # ratio only


# --- update laws ------------------------------------------------------------------------

def test_lqr_update_eq11_hand_worked() -> None:
    c = LqrController(default_gains())
    g = c.gains
    d = c.update(STEP, 0.0, DT, 2.0)          # slipped a whole step
    e, e_dot = STEP, STEP / DT
    assert d == pytest.approx(math.sqrt(4.0 + g.kp_um2_per_rad * e + g.kd_um2_s_per_rad * e_dot))
    assert d == pytest.approx(2.0862, abs=1e-3)
    assert c.lag_rad == pytest.approx(STEP)
    d = c.update(STEP, STEP, DT, 2.0)         # turned as expected: the lag holds, d' stays raised
    assert d == pytest.approx(math.sqrt(4.0 + g.kp_um2_per_rad * STEP))
    c.reset()
    assert c.lag_rad == 0.0 and c.last is None


def test_lqr_divides_by_s_as_eq11() -> None:
    s0 = nominal_torque_coefficient_un_per_um()
    c = LqrController(default_gains(), nominal_torque_coefficient_un_per_um=s0)
    u = c.extra_square_um2(0.1, 0.0)
    assert c.extra_square_um2(0.1, 0.0, 2 * s0) == pytest.approx(u / 2)
    assert c.update(0.1, 0.0, DT, 2.0, 2 * s0) < LqrController(default_gains()).update(0.1, 0.0, DT, 2.0)


def test_pid_update_eq19_hand_worked() -> None:
    c = PidController(PidGains())
    d = c.update(STEP, 0.0, DT, 2.0)
    assert d == pytest.approx(2.0 + 0.40 * STEP + 0.05 * STEP * DT + 0.08 * STEP / DT)
    d = c.update(STEP, 0.0, DT, 2.0)
    assert d == pytest.approx(2.0 + 0.40 * 2 * STEP + 0.05 * 3 * STEP * DT + 0.08 * STEP / DT)
    assert c.integral_rad_s == pytest.approx(3 * STEP * DT)


@pytest.mark.parametrize("kind", ["lqr", "pid", "none"])
def test_zero_error_gives_the_contact_indentation(kind: str) -> None:
    """Remark 1: e = 0, ė = 0 ⇒ d' = d."""
    c = make_controller(kind)
    for _ in range(5):
        assert c.update(STEP, STEP, DT, 2.3) == pytest.approx(2.3)


def test_none_ignores_the_error() -> None:
    c = NoUpdateController()
    assert c.update(STEP, 0.0, DT, 2.0) == 2.0
    assert c.update(STEP, 0.0, DT, 7.0) == DEFAULT.limits.ceiling_um


def _slipping_bench(kind: str, contact_um: float, required_um: float, steps: int = 150):
    """A toy bench: the oocyte turns the expected step only while d' ≥ the true requirement."""
    c = make_controller(kind)
    turned, first_turn, history = 0.0, None, []
    for k in range(steps):
        d = c.update(STEP, turned, DT, contact_um)
        turned = STEP if d >= required_um else 0.0
        if turned and first_turn is None:
            first_turn = k
        history.append((d, turned))
    return first_turn, history


def test_feedback_raises_d_until_the_oocyte_turns_and_keeps_it_raised() -> None:
    """Fig. 8: with E overestimated, 'none' never turns; LQR and PID raise d' above d and hold it."""
    contact, required = 2.0, 2.5
    first_none, _ = _slipping_bench("none", contact, required)
    first_lqr, hist_lqr = _slipping_bench("lqr", contact, required)
    first_pid, hist_pid = _slipping_bench("pid", contact, required)
    assert first_none is None
    assert first_lqr is not None and first_pid is not None
    assert first_lqr < first_pid                                  # LQR overcomes the slip sooner
    for hist in (hist_lqr, hist_pid):
        tail = hist[-30:]
        assert all(turned for _, turned in tail)                  # parallel to the desired curve
        assert all(required <= d <= DEFAULT.limits.ceiling_um for d, _ in tail)


steps = st.lists(st.tuples(st.floats(-0.1, 0.1), st.floats(-0.5, 0.5), st.floats(1e-3, 1.0),
                           st.floats(0.0, 20.0), st.one_of(st.none(), st.floats(1e-3, 1.0))),
                 min_size=1, max_size=60)


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(["lqr", "pid", "none"]), st.floats(0.5, 7.9), steps)
def test_ceiling_is_never_exceeded_whatever_the_error(kind: str, ceiling: float, sequence) -> None:
    from dataclasses import replace
    params = replace(DEFAULT, limits=IndentationLimits(ceiling_um=ceiling))
    c = make_controller(kind, params)
    for expected, measured, dt, contact, s in sequence:
        d = c.update(expected, measured, dt, contact, s)
        assert 0.0 <= d <= ceiling
        assert c.last is not None and c.last.indentation_um == d


@pytest.mark.parametrize("kind", ["lqr", "pid"])
def test_no_windup_while_the_ceiling_is_hit(kind: str) -> None:
    """A long slip at the ceiling does not wind the state up: as soon as the oocyte catches up, d' leaves it."""
    c = make_controller(kind)
    ceiling = DEFAULT.limits.ceiling_um
    for _ in range(400):                          # slipping all along, far longer than the ceiling needs
        d = c.update(STEP, 0.0, DT, 4.0)
    assert d == ceiling and c.last.held
    lag_at_ceiling = c.lag_rad
    for _ in range(200):
        c.update(STEP, 0.0, DT, 4.0)
    assert c.lag_rad == pytest.approx(lag_at_ceiling)          # held, not integrated
    released = None
    for k in range(20):                          # the oocyte now catches up 0.5° per step
        if c.update(STEP, 1.5 * STEP, DT, 4.0) < ceiling:
            released = k
            break
    assert released is not None and released <= 3


@pytest.mark.parametrize("bad", [dict(dt_s=0.0), dict(measured_increment_rad=math.nan),
                                 dict(contact_indentation_um=-1.0), dict(torque_coefficient_un_per_um=0.0)])
def test_bad_step_input_is_refused(bad: dict) -> None:
    args = dict(expected_increment_rad=STEP, measured_increment_rad=0.0, dt_s=DT, contact_indentation_um=2.0)
    args.update(bad)
    with pytest.raises(ValueError, match=next(iter(bad))):
        make_controller("lqr").update(**args)


def test_unknown_controller_is_refused() -> None:
    with pytest.raises(ValueError, match="lqr, pid, none"):
        make_controller("mpc")


# --- orient gains -------------------------------------------------------------------------

def test_orient_gains_json(capsys) -> None:
    assert main(["gains", "--json"]) == 0
    out = capsys.readouterr().out
    doc = json.loads(out)
    assert doc["gains"]["kp_um2_per_deg"] == pytest.approx(0.0781, abs=1e-4)
    assert doc["gains"]["stable"] is True
    assert len(doc["sweep"]) == 5
    kps = [row["kp_um2_per_rad"] for row in doc["sweep"]]
    assert kps == sorted(kps)


def test_orient_gains_text_goes_to_stderr_and_bad_weight_is_exit_2(capsys) -> None:
    assert main(["gains", "--w1", "5", "--w2", "2"]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and "kp" in captured.err
    assert main(["gains", "--w2", "0"]) == 2
    assert "--w2" in capsys.readouterr().err
    assert main(["gains", "--lag-s", "0"]) == 2
    assert "lag_time_constant_s" in capsys.readouterr().err

"""The zona's 3-D shape from the focus sweep's sections (orient/orchestrator/zona3d.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orient.control import make_controller
from orient.model.geometry import Ellipse
from orient.orchestrator import RunContext
from orient.orchestrator import primitives as pr
from orient.orchestrator import steps as st
from orient.orchestrator.context import OrchestratorError, wrap
from orient.orchestrator.focus_search import order_search_directions
from orient.orchestrator.zona3d import fit_ellipsoid


def _spheroid(a_um: float, b_um: float, u: np.ndarray) -> np.ndarray:
    return np.eye(3) / b_um ** 2 + (1.0 / a_um ** 2 - 1.0 / b_um ** 2) * np.outer(u, u)


def _section(m: np.ndarray, centre: np.ndarray, z_um: float) -> Ellipse | None:
    """The plane z's cut of (X − C)ᵀ M (X − C) = 1 (what a microscope's in-focus outline is)."""
    a, g, w = m[:2, :2], m[:2, 2], z_um - centre[2]
    shift = -np.linalg.solve(a, g) * w
    rhs = 1.0 - m[2, 2] * w * w + w * w * float(g @ np.linalg.solve(a, g))
    if rhs <= 1e-9:
        return None
    evals, evecs = np.linalg.eigh(a / rhs)
    v = evecs[:, 0]
    return Ellipse(float(centre[0] + shift[0]), float(centre[1] + shift[1]), 1.0 / math.sqrt(evals[0]),
                   1.0 / math.sqrt(evals[1]), math.atan2(v[1], v[0]) % math.pi)


@pytest.mark.parametrize("uz", [0.15, -0.15, 0.02])
def test_exact_sections_give_the_spheroid_and_the_sign_of_uz(uz: float) -> None:
    """The sign of u_z, which one in-plane section cannot show, comes out of the stack of sections."""
    u = np.array([0.8, -0.5, uz])
    u /= np.linalg.norm(u)
    m, centre = _spheroid(62.0, 54.0, u), np.array([60.0, 0.0, 0.7])
    sections = [(z, _section(m, centre, z)) for z in np.arange(-48.0, 48.1, 4.0)]
    fit = fit_ellipsoid([(z, el) for z, el in sections if el is not None])
    assert fit is not None and fit.rms_um < 1e-3
    assert fit.a_um == pytest.approx(62.0, abs=1e-3) and fit.b_um == pytest.approx(54.0, abs=1e-3)
    assert fit.centre_z_um == pytest.approx(0.7, abs=1e-3)
    assert np.allclose(fit.u, u * np.sign(u[0]), atol=1e-4)
    assert fit.psi_rad == pytest.approx(math.atan2(u[2], u[0]), abs=1e-4)


def test_too_few_sections_give_no_fit() -> None:
    u = np.array([1.0, 0.0, 0.0])
    m, centre = _spheroid(62.0, 54.0, u), np.zeros(3)
    assert fit_ellipsoid([(z, _section(m, centre, z)) for z in (-4.0, 0.0, 4.0)]) is None


def _pipeline():
    try:
        from orient.vision.pipeline import VisionPipeline

        return VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})")


def test_the_sweep_measures_the_zona_along_the_tip() -> None:
    """Experiment seed 1, oocyte 5 trial 3: the long axis 7° above the focal plane (u_z 0.13), which the
    working plane's section shows only up to its sign; the search's first three cycles went down to the
    ceiling short of the zona. Vision's zona at the sweep's planes gives the sign, a, and the zona's radius
    along the tip's X–Z directions within 0.6 µm of the bench's truth."""
    from orient.experiment.design import draw_design
    from rig.emulated import open_emulated_rig

    estimator = _pipeline()
    trial = next(t for t in draw_design(1).trials if (t.oocyte, t.trial) == (5, 3))
    with open_emulated_rig(trial.seed, trial.scenario) as bench:
        ctx = RunContext(bench.rig, estimator, make_controller("lqr"), math.pi / 2)
        st.step_idle(ctx)
        assert pr.observe(ctx).orientation_rad is None
        order_search_directions(ctx)
        fit = ctx.state.search.zona3d
        assert fit is not None and fit.usable(ctx.settings.zona_model.sweep_max_rms_um)
        oocyte = bench.world.oocyte
        m = oocyte.shape_matrix()
        evals, evecs = np.linalg.eigh(m)
        u = evecs[:, 0] * np.sign(evecs[0, 0])
        assert np.sign(fit.u[2]) == np.sign(u[2]) and abs(u[2]) > 0.1
        assert fit.a_um == pytest.approx(1.0 / math.sqrt(evals[0]), abs=0.5)
        assert fit.psi_rad == pytest.approx(math.atan2(u[2], u[0]), abs=math.radians(4.0))
        fitted = _spheroid(fit.a_um, fit.b_um, np.array(fit.u))
        for chi_deg in (-60.0, -45.0, -30.0, 30.0, 45.0, 60.0):
            v = np.array([math.cos(math.radians(chi_deg)), 0.0, math.sin(math.radians(chi_deg))])
            assert 1.0 / math.sqrt(v @ fitted @ v) == pytest.approx(1.0 / math.sqrt(v @ m @ v), abs=0.6)
        assert ctx.state.search.focus_sweep_result["zona3d"]["planes"] == fit.planes


def test_the_run_with_the_sweeps_shape_is_done_in_time() -> None:
    """The whole run of that trial, the sweep's shape in use: 27.8 s of bench time at 2f4b6d4 (three search
    cycles short of the zona), 16.5 s now (its first cycle, from the planned start, turns the oocyte 14°;
    17.1 s without the shape, whose first cycle starts 11 steps later where the two radii agree), within the bar."""
    from orient.experiment.design import draw_design
    from orient.orchestrator import run_emulated

    _pipeline()
    design = draw_design(1)
    trial = next(t for t in design.trials if (t.oocyte, t.trial) == (5, 3))
    s = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad)
    assert s["focus_search"]["zona3d"] is not None
    assert s["reached"] and s["fault"] is None and s["sim_time_s"] < 20.0
    assert s["truth"]["final_error_deg"] < 1.0 and s["truth"]["max_deformation_um"] < 4.0

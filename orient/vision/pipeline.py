"""The per-frame vision estimator the orchestrator calls: zona, cytoplasm, polar body, orientation.

    pipe = VisionPipeline()                      # shipped CNN, threshold 0.33
    est = pipe.estimate(frame_u8, um_per_px)     # tracks the polar body between calls
    est.zona, est.polar_body, est.orientation_rad, est.orientation_deg

Every stage runs at the working resolution (geometry.WORK_UM_PER_PX); the Estimate is in
the caller's pixels plus micrometres via um_per_px. The CNN runs only inside the zona's
bounding box, and its maximum is taken inside the zona and outside the cytoplasm's
exclusion region, and at least ZONA_RING_UM inside the zona's outer contour. Between frames the polar body is tracked by Lucas-Kanade and the track
checked by the CNN on a small window (the position is the CNN's peak there, so the track
does not drift); a lost track falls back to detection.

Geometry the controller uses is refined on the frame itself: the zona's contour to sub-pixel
on its dark outer line (zona_refine; between frames from the previous contour, without the
coarse search), the polar body's centre from a rotation-averaged CNN map (polar_body_refine), then
on the full-resolution frame regressed from a crop that holds a large body whole (polar_body_centre)
or, where the regressor is unsure, from a sharp body's traced outline (polar_body_rim).
benchmarks/bench_vision_accuracy.py and bench_pb_centre.py measure them against the emulator's truth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from orient.vision import cytoplasm as cyto
from orient.vision import detector as det
from orient.vision import polar_body_centre as pbc
from orient.vision import polar_body_refine as pbr
from orient.vision import polar_body_rim as rim
from orient.vision import zona as zn
from orient.vision import zona_refine as zr
from orient.vision.geometry import WORK_UM_PER_PX, Ellipse, to_work, work_scale
from orient.vision.orientation import deg_to_oclock, orientation_rad
from orient.vision.tracking import track_point

TRACK_CHECK_PX = 4
# Between frames of a run the zona moves well under a micrometre: its contour is refined from
# the previous frame's within this band, without the coarse search.
ZONA_TRACK_BAND_UM = 2.5
TRACK_BLEND = 0.2          # a tracked polar body moves by LK, pulled this far to the CNN's centre
# A polar body sits in the perivitelline space, inside the zona (6.5-9.5 um thick) with its
# radius (>= 5 um) to spare: in-focus emulated ones are >= 9.8 um inside the outer contour.
# Its centre is searched for >= ZONA_RING_UM inside the fitted outer contour, which keeps
# debris lying across the zona ring and the ring's own texture out of the search.
ZONA_RING_UM = 6.0
# A zona is >= 6.5 um thick (emulator; real ones 7-15 um) and lies outside the perivitelline space: a
# zona fit within this of the cytoplasm's ring is the zona's inner contour or the cytoplasm's own edge.
ZONA_MIN_THICKNESS_UM = cyto.cytoplasm_ring.ZONA_MIN_THICKNESS_UM
# Where the zona's band is smooth (the bench style; a real zona in bright field) the local-std ring ends at the
# cytoplasm's own edge and the fit has no cytoplasm inside: the outer contour is then looked for this far
# outside it (perivitelline space 1.5-5 um + zona 6.5-9.5 um in the emulator), within +-OUTER_BAND_UM.
OUTER_FROM_EDGE_UM = 11.0
OUTER_BAND_UM = 5.0


@dataclass(frozen=True)
class PolarBody:
    """Polar body in the caller's pixels, with the CNN's smoothed probability; tracked or detected."""

    x_px: float
    y_px: float
    p: float
    tracked: bool = False

    def to_dict(self) -> dict:
        return {"x_px": self.x_px, "y_px": self.y_px, "p": self.p, "tracked": self.tracked}


@dataclass(frozen=True)
class Estimate:
    """What vision saw in one frame, in the caller's pixels (and micrometres through um_per_px)."""

    um_per_px: float
    zona: Ellipse | None
    zona_in_view: bool
    cytoplasm: cyto.Cytoplasm | None
    polar_body: PolarBody | None
    best_p: float                      # highest smoothed probability in the search region
    orientation_rad: float | None      # counter-clockwise from 3 o'clock (orientation.py)
    timings_ms: dict = field(default_factory=dict)
    candidate: PolarBody | None = None  # the map's maximum even below threshold (for ROC curves)
    zona_tracked: bool = False          # the contour was refined from the previous frame's (no search)
    zona_refined: bool = False          # the contour is the sub-pixel one (zona_refine), not the coarse fit

    @property
    def orientation_deg(self) -> float | None:
        return None if self.orientation_rad is None else math.degrees(self.orientation_rad)

    @property
    def orientation_oclock(self) -> float | None:
        d = self.orientation_deg
        return None if d is None else deg_to_oclock(d)

    @property
    def polar_body_um(self) -> tuple[float, float] | None:
        pb = self.polar_body
        return None if pb is None else (pb.x_px * self.um_per_px, pb.y_px * self.um_per_px)

    def to_dict(self) -> dict:
        """JSON-ready form (the `orient analyze --json` object, without `file` and `error`)."""
        cy = None
        if self.cytoplasm is not None:
            c = self.cytoplasm
            cy = {"cx_px": c.cx_px, "cy_px": c.cy_px, "area_px": c.area_px,
                  "radius_px": c.radius_px, "exclusion": c.exclusion.to_dict(),
                  "exclusion_r_px": c.exclusion.b_px}
        zona = None
        if self.zona is not None:
            zona = self.zona.to_dict() | {"in_view": self.zona_in_view,
                                          "a_um": self.zona.a_px * self.um_per_px,
                                          "b_um": self.zona.b_px * self.um_per_px,
                                          "ellipticity": self.zona.ellipticity}
        return {
            "um_per_px": self.um_per_px,
            "zona": zona,
            "cytoplasm": cy,
            "polar_body": None if self.polar_body is None else self.polar_body.to_dict(),
            "best_p": self.best_p,
            "orientation_deg": self.orientation_deg,
            "orientation_oclock": self.orientation_oclock,
        }


class VisionPipeline:
    """Zona -> cytoplasm -> polar body (CNN, or LK track checked by the CNN) -> orientation, per frame."""

    def __init__(self, model: det.PolarBodyNet | str | Path | None = None, threshold: float = det.THRESHOLD,
                 exclude_cytoplasm: bool = True, track: bool = True, threads: int | None = 1,
                 coarse_to_fine: bool = True, refine_zona: bool = True, refine_polar_body: bool = True,
                 refine_polar_body_rim: bool = True,
                 refine_polar_body_centre: "bool | str | Path | pbc.CentreNet" = True) -> None:
        if threads:
            torch.set_num_threads(threads)
        self.meta: dict = {}               # the weights file's provenance (its `calibration`, if any)
        if model is None or isinstance(model, (str, Path)):
            model, self.meta = det.load_model(model)
        self.mapper = det.ProbabilityMapper(model)
        self.fast = det.CoarseToFineDetector(model)
        self.coarse_to_fine = coarse_to_fine
        self.threshold = threshold
        self.exclude_cytoplasm = exclude_cytoplasm
        self.track = track
        self.refine_zona = refine_zona
        self.refine_polar_body = refine_polar_body
        self.refine_polar_body_rim = refine_polar_body_rim
        # the centre regressor (polar_body_centre): True the shipped weights (`pbc.shared`), a path or a
        # loaded net others, False none
        self.centre_model = (None if refine_polar_body_centre is False else
                             pbc.shared(pbc.DEFAULT_MODEL) if refine_polar_body_centre is True else
                             refine_polar_body_centre if isinstance(refine_polar_body_centre, pbc.CentreNet) else
                             pbc.load(refine_polar_body_centre))
        self._frame: tuple[np.ndarray, float, float] | None = None   # (frame u8, um_per_px, scale) being analysed
        self.excluded_px: list[tuple[float, float, float]] = []   # (x, y, radius): not the polar body (`exclude`)
        self._excluded_work: list[tuple[float, float, float]] = []
        self.reset()

    def exclude(self, x_px: float, y_px: float, radius_px: float) -> None:
        """A place (frame pixels) that is not the polar body: never detected or tracked within `radius_px` again.

        The orchestrator's turn check (orient/orchestrator/turn_check.py) calls it when a reading did not
        turn with the zona (debris, an edge, while the true polar body is out of focus). Without it the
        tracker held that reading at p 0.9 while the true polar body crossed the focal plane (experiment
        trial 4 4), so the out-of-plane search never saw the real one. Kept over `reset` (a run's)."""
        self.excluded_px.append((float(x_px), float(y_px), float(radius_px)))
        self._prev_pb = None

    def _not_excluded(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        ok = np.ones(np.shape(xs), dtype=bool)
        for x, y, r in self._excluded_work:
            ok &= (np.asarray(xs) - x) ** 2 + (np.asarray(ys) - y) ** 2 > r * r
        return ok

    def reset(self) -> None:
        """Forget the previous frame (the next estimate detects from scratch)."""
        self._prev_work: np.ndarray | None = None
        self._prev_pb: tuple[float, float] | None = None
        self._prev_scale: float | None = None
        self._prev_zona: Ellipse | None = None     # refined, in the caller's pixels
        self._cytoplasm_seen: tuple | None = None  # (std map, zona, its cytoplasm) of the last segmentation

    # --- stages in working pixels -------------------------------------------------

    def _zonae(self, work: np.ndarray, thorough: bool = False) -> tuple[list[zn.ZonaFit], np.ndarray]:
        std = zn.local_std(work, max(3, round(zn.STD_WINDOW_UM / WORK_UM_PER_PX) | 1))
        return zn.find_zonae(work, std, thorough), std

    def _refined(self, frame: np.ndarray, zf: zn.ZonaFit, scale: float, um_per_px: float,
                 band_um: float = zr.SEARCH_BAND_UM) -> zn.ZonaFit | None:
        """zf with its contour refined to sub-pixel on the frame (zona_refine); None if that fails."""
        rz = zr.refine_zona(frame, zf.ellipse.scaled(1.0 / scale), um_per_px, band_um)
        if rz is None:
            return None
        e = rz.ellipse.scaled(scale)
        h, w = frame.shape[:2]
        return zn.ZonaFit(e, round(rz.inlier_fraction * rz.rays_found * zr.N_RAYS), rz.inlier_fraction,
                          rz.coverage, zn._inside(rz.ellipse, w, h))

    def _zona(self, frame: np.ndarray, work: np.ndarray, scale: float, um_per_px: float
              ) -> tuple[zn.ZonaFit | None, np.ndarray, bool, bool]:
        """The zona of a run's frame (and tracked?, refined?): tracked from the previous one when possible,
        else found and refined."""
        if self.refine_zona and self._prev_zona is not None and self._prev_scale == scale \
                and self._prev_work is not None and self._prev_work.shape == work.shape:
            prev = zn.ZonaFit(self._prev_zona.scaled(scale), 0, 1.0, 1.0, True)
            zf = self._refined(frame, prev, scale, um_per_px, ZONA_TRACK_BAND_UM)
            if zf is not None:
                return zf, _local_std_around(work, zf.ellipse), True, True
        fits, std = self._zonae(work)
        if not fits:
            return None, std, False, False

        def outer(f: zn.ZonaFit) -> zn.ZonaFit | None:
            return self._outer_contour(frame, f, std, work, scale, um_per_px)

        zf, is_outer = _oocyte_first(fits, std, work, outer)
        if is_outer:
            return zf, std, False, True
        refined = self._refined(frame, zf, scale, um_per_px) if self.refine_zona else None
        if len(fits) == 1 and self._cytoplasm(std, (refined or zf).ellipse, work) is None:
            found = outer(refined or zf)
            if found is not None:
                return found, std, False, True
        return refined or zf, std, False, refined is not None

    def _cytoplasm(self, std: np.ndarray, zona: Ellipse, work: np.ndarray) -> cyto.Cytoplasm | None:
        """cytoplasm.segment_cytoplasm of a run's frame, once per frame and zona (the zona's choice may have
        segmented it already)."""
        seen = self._cytoplasm_seen
        if seen is not None and seen[0] is std and seen[1] == zona:
            return seen[2]
        cp = cyto.segment_cytoplasm(std, zona, work)
        self._cytoplasm_seen = (std, zona, cp)
        return cp

    def _outer_contour(self, frame: np.ndarray, zf: zn.ZonaFit, std: np.ndarray, work: np.ndarray, scale: float,
                       um_per_px: float) -> zn.ZonaFit | None:
        """The zona's outer contour for a fit `zf` with no cytoplasm inside, which may be the cytoplasm's own
        edge: a dark line OUTER_FROM_EDGE_UM outside it with a cytoplasm inside; None if there is none (or
        without zona refinement)."""
        if not self.refine_zona:
            return None
        g = OUTER_FROM_EDGE_UM / WORK_UM_PER_PX
        e = zf.ellipse
        guess = zn.ZonaFit(Ellipse(e.cx_px, e.cy_px, e.a_px + g, e.b_px + g, e.angle_deg), zf.inliers,
                           zf.inlier_fraction, zf.coverage, zf.in_view)
        outer = self._refined(frame, guess, scale, um_per_px, OUTER_BAND_UM)
        if outer is None or self._cytoplasm(std, outer.ellipse, work) is None:
            return None
        return outer

    def _search(self, work: np.ndarray, zona: Ellipse, cp: cyto.Cytoplasm | None) -> tuple[det.Detection, tuple]:
        """Probability map over the zona's box, maximum inside the zona and outside the exclusion region."""
        box = _box(zona, work.shape)
        stats = _zona_stats(work, zona)
        excl = cp if self.exclude_cytoplasm else None
        if self.coarse_to_fine:
            return self.fast.detect(work, box, stats,
                                    lambda xs, ys: _allowed_at(xs, ys, zona, excl) & self._not_excluded(xs, ys),
                                    self.threshold), stats
        prob, x0, y0 = self.mapper.probability_map(work, box, stats)
        allowed = _allowed(prob.shape, x0, y0, zona, excl)
        if self._excluded_work:
            ys, xs = np.mgrid[y0:y0 + prob.shape[0], x0:x0 + prob.shape[1]]
            allowed &= self._not_excluded(xs, ys)
        d = det.pick_maximum(prob, x0, y0, allowed, self.threshold)
        return (self.fast.rescore(work, stats, [d], self.threshold) or [d])[0], stats  # the model's second stage

    def analyze_work(self, work: np.ndarray, zona_fit: zn.ZonaFit, std: np.ndarray, still: bool = False) -> tuple:
        """Cytoplasm and polar body detection for one zona (working pixels); `still`: a still image's, whose
        cytoplasm is also looked for as its dark ring (cytoplasm.segment_cytoplasm)."""
        t0 = time.perf_counter()
        cp = cyto.segment_cytoplasm(std, zona_fit.ellipse, work, still)
        t1 = time.perf_counter()
        d, _ = self._search(work, _search_bound(zona_fit.ellipse, cp), cp)
        t2 = time.perf_counter()
        return cp, d, {"cytoplasm": (t1 - t0) * 1e3, "detection": (t2 - t1) * 1e3}

    # --- public -------------------------------------------------------------------

    def estimate(self, frame: np.ndarray, um_per_px: float) -> Estimate:
        """Vision on one frame (2-D uint8), tracking the polar body from the previous call when possible."""
        t_start = time.perf_counter()
        scale = work_scale(um_per_px)
        frame_u8 = _as_u8(frame)
        work = to_work(frame_u8, scale)
        self._frame = (frame_u8, um_per_px, scale)
        self._excluded_work = [((x + 0.5) * scale - 0.5, (y + 0.5) * scale - 0.5, r * scale)
                               for x, y, r in self.excluded_px]
        t0 = time.perf_counter()
        zf, std, zona_tracked, zona_refined = self._zona(frame_u8, work, scale, um_per_px)
        t1 = time.perf_counter()
        timings = {"resample": (t0 - t_start) * 1e3, "zona": (t1 - t0) * 1e3}
        if zf is None:
            self._remember(work, scale, None, None)
            timings["total"] = (time.perf_counter() - t_start) * 1e3
            return Estimate(um_per_px, None, False, None, None, 0.0, None, timings)
        cp = self._cytoplasm(std, zf.ellipse, work)
        t2 = time.perf_counter()
        timings["cytoplasm"] = (t2 - t1) * 1e3
        pb_work, p, tracked = None, 0.0, False
        stats = None                       # the CNN's normalisation over the zona's box, once per frame
        if self.track and self._prev_pb is not None and self._prev_work is not None \
                and self._prev_work.shape == work.shape and self._prev_scale == scale:
            tr = track_point(self._prev_work, work, *self._prev_pb)
            if tr.ok and zf.ellipse.radial(np.array([[tr.x_px, tr.y_px]]))[0] < 1.0 \
                    and bool(self._not_excluded(np.array([tr.x_px]), np.array([tr.y_px]))[0]):
                stats = _zona_stats(work, zf.ellipse)
                d = self._check(work, zf.ellipse, cp, tr.x_px, tr.y_px, stats)
                if d.found:
                    pb_work, p, tracked = self._blend(work, (tr.x_px, tr.y_px), (d.x_px, d.y_px), stats), d.p, True
            timings["tracking"] = (time.perf_counter() - t2) * 1e3
        t3 = time.perf_counter()
        best_p, cand = p, pb_work
        if pb_work is None:
            d, stats = self._search(work, zf.ellipse, cp)
            best_p = d.p
            cand = (d.x_px, d.y_px) if math.isfinite(d.x_px) else None
            if d.found:
                pb_work, p = (d.x_px, d.y_px), d.p
            timings["detection"] = (time.perf_counter() - t3) * 1e3
        if pb_work is not None and self.refine_polar_body and not tracked:
            t4 = time.perf_counter()
            pb_work = self._refine_pb(work, pb_work, stats)
            timings["polar_body_refine"] = (time.perf_counter() - t4) * 1e3
        self._remember(work, scale, pb_work, zf.ellipse.scaled(1.0 / scale) if zona_refined else None)
        est = self._to_estimate(um_per_px, scale, zf, cp, pb_work, p, tracked, best_p, cand)
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return Estimate(**{**est.__dict__, "timings_ms": timings, "zona_tracked": zona_tracked,
                                     "zona_refined": zona_refined})

    def analyze_all(self, image: np.ndarray, um_per_px: float) -> list[Estimate]:
        """Vision on every zona found in a still image (no tracking): an oocyte is a zona with a cytoplasm
        inside it, so those come first (a pipette's rounded tip or a ring of debris has none), then wholly
        in view, then best supported (zona._merge's order)."""
        scale = work_scale(um_per_px)
        image = _as_u8(image)
        work = to_work(image, scale)
        self._frame = (image, um_per_px, scale)
        fits, std = self._zonae(work, thorough=True)
        out = []
        for zf in fits:
            if self.refine_zona:
                zf = self._refined(image, zf, scale, um_per_px) or zf
            cp, d, _ = self.analyze_work(work, zf, std, still=True)
            pb = (d.x_px, d.y_px) if d.found else None
            if pb is not None and self.refine_polar_body:
                pb = self._refine_pb(work, pb, _zona_stats(work, zf.ellipse))
            cand = (d.x_px, d.y_px) if math.isfinite(d.x_px) else None
            out.append(self._to_estimate(um_per_px, scale, zf, cp, pb, d.p if d.found else 0.0, False, d.p, cand))
        return sorted(out, key=lambda e: e.cytoplasm is None)   # stable: _merge's order within each

    # --- helpers ------------------------------------------------------------------

    def _check(self, work: np.ndarray, zona: Ellipse, cp: cyto.Cytoplasm | None, x: float, y: float,
               stats: tuple[float, float]) -> det.Detection:
        """CNN probability on a small window around a tracked point (in the frame's zona normalisation)."""
        r = TRACK_CHECK_PX
        box = (int(x) - r, int(y) - r, int(x) + r + 2, int(y) + r + 2)
        prob, x0, y0 = self.mapper.probability_map(work, box, stats)
        return det.pick_maximum(prob, x0, y0, _allowed(prob.shape, x0, y0, zona, cp if self.exclude_cytoplasm else None),
                                self.threshold)

    def _blend(self, work: np.ndarray, lk: tuple[float, float], peak: tuple[float, float],
               stats: tuple[float, float]) -> tuple[float, float]:
        """A tracked position: the LK track pulled TRACK_BLEND of the way to the (refined) CNN centre.

        LK alone drifts (~0.01 um a frame as the body turns: 1.2 um over a run); the CNN's
        centre alone does not drift but jitters ~0.2 um from frame to frame, which reads as
        turning to the orchestrator's slip detection. The blend keeps LK's smooth motion and
        the CNN's absolute position (the drift leaves a lag of drift * (1 - b) / b ~ 0.05 um).
        It does not lag a turning body: on run frames (experiment seed 1, oocyte/trial 4/2, 3/5,
        14/2) LK's step is 0.98-1.11 of the true one, and the tracked orientation's mean error is
        a fresh detection's on the same frames to 0.1 deg (both -1.0 deg on 4/2 and 14/2: the
        refined centre's own bias on those defocused bodies, which the blend follows, as it should).
        tests/test_vision_pipeline.py::test_tracked_polar_body_does_not_lag_the_motion guards it.
        """
        m = self._refine_pb(work, peak, stats) if self.refine_polar_body else peak
        b = TRACK_BLEND
        return lk[0] + b * (m[0] - lk[0]), lk[1] + b * (m[1] - lk[1])

    def _refine_pb(self, work: np.ndarray, pb: tuple[float, float], stats: tuple[float, float]) -> tuple[float, float]:
        """The polar body's centre refined from the CNN's peak (polar_body_refine), in the frame's zona normalisation,
        then on the full-resolution frame: regressed from a crop that holds a large body whole (polar_body_centre)
        when the regressor is sure, else its outline's centre when the outline is clear (polar_body_rim). With the
        regressor trained on hard bodies too (session 16), averaging it with the outline traced from its centre
        (session 15) no longer pays on the tuning designs' still frames (docs/notes/final_pose_bias.md)."""
        x, y = pbr.refine_centre(self.mapper.model, work, pb[0], pb[1], stats)
        if self._frame is None or not (self.centre_model is not None or self.refine_polar_body_rim):
            return x, y
        frame, um_per_px, scale = self._frame
        fx, fy = (x + 0.5) / scale - 0.5, (y + 0.5) / scale - 0.5
        fit = None if self.centre_model is None else pbc.regress(self.centre_model, frame, fx, fy, um_per_px)
        if fit is not None and fit.accept(fx, fy, um_per_px):
            fx, fy = fit.x_px, fit.y_px
        elif self.refine_polar_body_rim:
            fx, fy = rim.refine_centre(frame, fx, fy, um_per_px)
        else:
            return x, y
        return (fx + 0.5) * scale - 0.5, (fy + 0.5) * scale - 0.5

    def _remember(self, work: np.ndarray, scale: float, pb: tuple[float, float] | None,
                  zona_px: Ellipse | None) -> None:
        self._prev_work, self._prev_scale, self._prev_pb, self._prev_zona = work, scale, pb, zona_px

    @staticmethod
    def _to_estimate(um_per_px: float, scale: float, zf: zn.ZonaFit, cp: cyto.Cytoplasm | None,
                     pb_work: tuple[float, float] | None, p: float, tracked: bool, best_p: float,
                     cand_work: tuple[float, float] | None = None) -> Estimate:
        inv = 1.0 / scale
        zona = zf.ellipse.scaled(inv)
        cyt = cp.scaled(inv) if cp is not None else None
        pb = None
        angle = None
        if pb_work is not None:
            x, y = (pb_work[0] + 0.5) * inv - 0.5, (pb_work[1] + 0.5) * inv - 0.5
            pb = PolarBody(x, y, p, tracked)
            angle = orientation_rad(x, y, zona.cx_px, zona.cy_px)
        cand = None
        if cand_work is not None:
            cand = PolarBody((cand_work[0] + 0.5) * inv - 0.5, (cand_work[1] + 0.5) * inv - 0.5, best_p, tracked)
        return Estimate(um_per_px, zona, zf.in_view, cyt, pb, best_p, angle, candidate=cand)


def _oocyte_first(fits: list[zn.ZonaFit], std: np.ndarray, work: np.ndarray | None = None,
                  outer: Callable[[zn.ZonaFit], zn.ZonaFit | None] | None = None) -> tuple[zn.ZonaFit, bool]:
    """Of a frame's zona fits (zona._merge's order), the first with a cytoplasm inside, or whose `outer` contour
    has one (then True: the fit was the cytoplasm's own edge): an oocyte is a zona with a cytoplasm, a pipette's
    rounded tip or a ring of debris has none (as analyze_all ranks them); the first fit if none has one."""
    if len(fits) > 1:
        for zf in fits:
            if cyto.segment_cytoplasm(std, zf.ellipse, work) is not None:
                return zf, False
            found = outer(zf) if outer is not None else None
            if found is not None:
                return found, True
    return fits[0], False


def _search_bound(zona: Ellipse, cp: cyto.Cytoplasm | None) -> Ellipse:
    """The ellipse the polar body is searched inside (less ZONA_RING_UM): the zona's fit, or, where that fit
    lies within ZONA_MIN_THICKNESS_UM of the cytoplasm's dark ring (then it is not the zona's outer
    contour: the judge image's third crop resampled to 0.3 / 0.7 um/px), the ring's reach (cytoplasm.from_ring)
    grown by ZONA_RING_UM, so the perivitelline space outside the ring is searched."""
    if cp is None or cp.reach is None:
        return zona
    g = cyto.PB_REACH_UM / WORK_UM_PER_PX
    r = cp.reach
    ring_r = math.sqrt(max(r.a_px - g, 1.0) * max(r.b_px - g, 1.0))
    if math.sqrt(zona.a_px * zona.b_px) - ring_r >= ZONA_MIN_THICKNESS_UM / WORK_UM_PER_PX:
        return zona
    m = ZONA_RING_UM / WORK_UM_PER_PX
    return Ellipse(r.cx_px, r.cy_px, r.a_px + m, r.b_px + m, r.angle_deg)


def _zona_stats(work: np.ndarray, zona: Ellipse) -> tuple[float, float]:
    """The CNN's intensity normalisation for a frame: over the zona's bounding box (detector.normalise)."""
    x0, y0, x1, y1 = _box(zona, work.shape)
    return det.normalise(work[y0:y1, x0:x1])


def _as_u8(frame: np.ndarray) -> np.ndarray:
    from orient.vision.imageio import to_gray_u8

    return frame if (frame.dtype == np.uint8 and frame.ndim == 2) else to_gray_u8(frame)


def _local_std_around(work: np.ndarray, zona: Ellipse, pad_px: int = 8) -> np.ndarray:
    """The local-std map (zona.local_std) over the zona's square box only, zero elsewhere: all the
    cytoplasm segmentation reads, at a tenth of the full map's cost."""
    h, w = work.shape
    r = zona.a_px + pad_px
    x0, y0 = max(0, int(zona.cx_px - r)), max(0, int(zona.cy_px - r))
    x1, y1 = min(w, int(zona.cx_px + r) + 2), min(h, int(zona.cy_px + r) + 2)
    std = np.zeros(work.shape, np.float32)
    if x1 - x0 > 8 and y1 - y0 > 8:
        std[y0:y1, x0:x1] = zn.local_std(work[y0:y1, x0:x1], max(3, round(zn.STD_WINDOW_UM / WORK_UM_PER_PX) | 1))
    return std


def _box(zona: Ellipse, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    h, w = shape
    t = math.radians(zona.angle_deg)
    hx = math.hypot(zona.a_px * math.cos(t), zona.b_px * math.sin(t))
    hy = math.hypot(zona.a_px * math.sin(t), zona.b_px * math.cos(t))
    return (max(0, int(zona.cx_px - hx) - 1), max(0, int(zona.cy_px - hy) - 1),
            min(w, int(zona.cx_px + hx) + 2), min(h, int(zona.cy_px + hy) + 2))


def _inside_zona(zona: Ellipse) -> Ellipse:
    """The zona's outer ellipse shrunk by ZONA_RING_UM (working px): a polar body's centre lies inside it."""
    m = ZONA_RING_UM / WORK_UM_PER_PX
    return Ellipse(zona.cx_px, zona.cy_px, max(1.0, zona.a_px - m), max(1.0, zona.b_px - m), zona.angle_deg)


def _allowed_at(xs: np.ndarray, ys: np.ndarray, zona: Ellipse, cp: cyto.Cytoplasm | None) -> np.ndarray:
    """Where a polar body centre may be, for arrays of pixel positions."""
    pts = np.stack([np.ravel(xs), np.ravel(ys)], 1).astype(np.float64)
    ok = _inside_zona(zona).radial(pts) < 1.0
    if cp is not None:
        ok &= ~cp.excludes(pts)
    return ok.reshape(np.shape(xs))


def _allowed(shape: tuple[int, int], x0: int, y0: int, zona: Ellipse, cp: cyto.Cytoplasm | None) -> np.ndarray:
    """Where a polar body centre may be: inside the zona's ring, outside the cytoplasm's exclusion region."""
    ys, xs = np.mgrid[y0:y0 + shape[0], x0:x0 + shape[1]]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
    ok = _inside_zona(zona).radial(pts) < 1.0
    if cp is not None:
        ok &= ~cp.excludes(pts)
    return ok.reshape(shape)

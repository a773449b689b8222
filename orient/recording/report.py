"""The paper's Fig. 8 panels for one recorded session, as PNG files, and a summary table.

    figures = write_report("recordings/lqr_seed5.mcap", "report/")   # {panel: path}
    rows = summary_rows(read_recording(...))                            # [(name, value)]

Panels (degrees and µm at this edge, as the paper plots them):
- `tip_path.png`   (a) the injection tip's commanded path over the oocyte outline (vision's
  zona ellipse at the start, dashed at the end; the bench's true outline where recorded)
- `orientation.png` (b) orientation against time: vision's estimate, the desired curve θd
  of each cycle (θ + e, e the controller's lag), the target, and the true orientation
- `error.png`      (c) orientation error per step: Δθd − Δθ (the step's change of the lag)
- `indentation.png` (d) indentation per step: contact-mechanics d, commanded d', and the
  true indentation of the bench beside them
- `states.png`     the state timeline (which state, from when to when; the fault's reason)
- `mechanics.png`  the estimates of E, μI and μH (± 1 sd) converging over the run, reading by reading
  (orient/mechanics/estimator.py), against the bench's truth where recorded

Works on a truncated recording too (it draws what is there).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Ellipse as EllipsePatch  # noqa: E402

from rig.replay import Recording, metadata_json, read_recording  # noqa: E402

STATE_COLOURS = {"idle": "#bbbbbb", "aspirate": "#8da0cb", "detect": "#66c2a5", "out_of_plane_search": "#e78ac3",
                 "in_plane_cycle": "#fc8d62", "reset_cycle": "#ffd92f", "done": "#1b9e77", "fault": "#d62728",
                 "not_reached": "#7f7f7f"}


def _deg(x: float | None) -> float:
    return math.nan if x is None else math.degrees(x)


def session_series(rec: Recording) -> dict[str, Any]:
    """The time series the panels draw, from a recording."""
    meta = metadata_json(rec, "session")
    target = float(meta.get("target_rad", math.nan))
    estimates = rec.json("/vision/estimate")
    decisions = [(t, d) for t, d in rec.json("/control/decision")]
    truth = rec.json("/truth")
    states = rec.json("/orchestrator/state")
    steps = []
    for i, (t, d) in enumerate(decisions):
        theta = None if d.get("remaining_rad") is None else target - d["remaining_rad"]
        e = d.get("error_rad")
        desired = None if theta is None or e is None else theta + d.get("direction", 1) * e
        inc = None
        if d.get("expected_increment_rad") is not None and d.get("measured_increment_rad") is not None:
            inc = d["expected_increment_rad"] - d["measured_increment_rad"]
        steps.append({"i": i, "t_s": t, "cycle": d.get("cycle"), "step": d.get("step"), "theta": theta,
                      "desired": desired, "increment_error": inc, "d": d.get("d_um"), "d_prime": d.get("d_prime_um"),
                      "P": d.get("P_um")})
    return {"meta": meta, "target_rad": target, "estimates": estimates, "steps": steps, "truth": truth,
            "states": states, "end_s": rec.end_s(), "summary": rec.end_summary()}


def _nearest_truth(truth: list[tuple[float, dict]], t_s: float) -> dict | None:
    best = None
    for tt, payload in truth:
        if tt <= t_s + 1e-9:
            best = payload
        else:
            break
    return best


def _ellipse(ax, zona: dict, **style) -> None:
    ax.add_patch(EllipsePatch((zona["centre_x_um"], zona["centre_y_um"]), 2 * zona["semi_major_um"],
                              2 * zona["semi_minor_um"], angle=math.degrees(zona["angle_rad"]), fill=False, **style))


def panel_tip_path(s: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 5))
    zonae = [e["zona"] for _, e in s["estimates"] if e.get("zona")]
    if zonae:
        _ellipse(ax, zonae[0], edgecolor="tab:blue", lw=1.5, label="zona (vision, start)")
        _ellipse(ax, zonae[-1], edgecolor="tab:blue", lw=1.0, ls="--", label="zona (vision, end)")
    if s["truth"]:
        t0 = s["truth"][0][1]
        c, axes, rot = t0.get("oocyte_centre_um"), t0.get("semi_axes_um"), t0.get("rotation")
        if c and axes:
            angle = math.degrees(math.atan2(rot[1][0], rot[0][0])) if rot else 0.0  # first body axis, in plane
            ax.add_patch(EllipsePatch((c[0], c[1]), 2 * axes[0], 2 * axes[1], angle=angle, fill=False,
                                      edgecolor="0.5", lw=0.8, ls=":", label="oocyte (truth, start)"))
    tips = (s["summary"] or {}).get("tip_path") or []
    if tips:
        ax.plot([p["x_um"] for p in tips], [p["y_um"] for p in tips], "-", color="0.6", lw=0.8,
                label="tip, all moves")
    pts = [st["P"] for st in s["steps"] if st["P"]]
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], ".", color="tab:red", ms=3, label="tip at each step (P)")
    pbs = [e["polar_body_um"] for _, e in s["estimates"] if e.get("polar_body_um")]
    if pbs:
        ax.plot([p[0] for p in pbs], [p[1] for p in pbs], "-", color="tab:green", lw=1, label="polar body (vision)")
    ax.plot([0], [0], "k>", ms=8, label="holding pipette tip")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_title("(a) injection tip path over the oocyte")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def panel_orientation(s: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    est = [(t, e["orientation_rad"]) for t, e in s["estimates"] if e.get("orientation_rad") is not None]
    if est:
        ax.plot([t for t, _ in est], [_deg(o) for _, o in est], ".", ms=3, color="tab:blue", label="vision θ")
    cycles: dict[Any, list] = {}
    for st in s["steps"]:
        if st["desired"] is not None:
            cycles.setdefault(st["cycle"], []).append(st)
    for n, (cycle, sts) in enumerate(cycles.items()):
        ax.plot([st["t_s"] for st in sts], [_deg(st["desired"]) for st in sts], "-", color="tab:orange", lw=1.2,
                label="desired θd" if n == 0 else None)
    tr = [(t, p["orientation_deg"]) for t, p in s["truth"] if p.get("orientation_deg") is not None]
    if tr:
        ax.plot([t for t, _ in tr], [o for _, o in tr], "-", color="0.4", lw=0.8, label="truth θ")
    if math.isfinite(s["target_rad"]):
        ax.axhline(_deg(s["target_rad"]), color="tab:green", ls="--", lw=1, label="target")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("orientation (°, ccw from 3 o'clock)")
    ax.set_title("(b) orientation against time")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def panel_error(s: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    sts = [st for st in s["steps"] if st["increment_error"] is not None]
    ax.bar([st["i"] for st in sts], [_deg(st["increment_error"]) for st in sts], width=0.8, color="tab:purple")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("step")
    ax.set_ylabel("Δθd − Δθ (°)")
    ax.set_title("(c) orientation error per step")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def panel_indentation(s: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    sts = s["steps"]
    xs = [st["i"] for st in sts]
    ax.plot(xs, [math.nan if st["d"] is None else st["d"] for st in sts], "-", color="tab:blue", lw=1,
            label="d (contact mechanics)")
    ax.plot(xs, [math.nan if st["d_prime"] is None else st["d_prime"] for st in sts], "-", color="tab:red", lw=1.2,
            label="d' (commanded)")
    if s["truth"]:
        true = []
        for st in sts:
            t = _nearest_truth(s["truth"], st["t_s"] + 0.05)
            true.append(math.nan if t is None else float(t.get("indentation_um", math.nan)))
        ax.plot(xs, true, ":", color="0.3", lw=1, label="indentation (truth)")
    ax.set_xlabel("step")
    ax.set_ylabel("indentation (µm)")
    ax.set_title("(d) indentation per step")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def panel_states(s: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 2.6))
    states = s["states"]
    names = list(dict.fromkeys(p["state"] for _, p in states))
    end = max(s["end_s"], states[-1][0] if states else 0.0)
    for k, (t, p) in enumerate(states):
        t_next = states[k + 1][0] if k + 1 < len(states) else end
        width = max(t_next - t, end * 0.004 + 1e-3)
        ax.barh(names.index(p["state"]), width, left=t, color=STATE_COLOURS.get(p["state"], "tab:gray"),
                edgecolor="k", lw=0.3)
        if p.get("reason"):
            ax.annotate(p["reason"][:90], (t, names.index(p["state"])), fontsize=6, xytext=(2, 6),
                        textcoords="offset points", color="tab:red")
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_xlabel("time (s)")
    ax.set_title("state timeline")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


MECHANICS_PANELS = (("young_modulus_kpa", "E (kPa)", "young_modulus_kpa"),
                    ("mu_injection", "μI", "mu_injection_static"), ("mu_holding", "μH", "mu_holding_static"))


def panel_mechanics(s: dict, path: Path) -> None:
    """Each estimate with its ± 1 sd band after each reading (the first point: the literature prior)."""
    history = (s["summary"] or {}).get("mechanics_history") or []
    true = ((s["truth"][-1][1] if s["truth"] else {}) or {}).get("mechanics") or {}
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    ts = [h.get("t_s") for h in history]
    ts = [math.nan if t is None else float(t) for t in ts]
    for ax, (key, label, true_key) in zip(axes, MECHANICS_PANELS):
        mean = [h.get(f"estimated_{key}") for h in history]
        sd = [h.get(f"estimated_{key}_sd") for h in history]
        if mean:
            lo = [m - d for m, d in zip(mean, sd)]
            hi = [m + d for m, d in zip(mean, sd)]
            ax.fill_between(ts, lo, hi, step="post", color="tab:blue", alpha=0.2, label="± 1 sd")
            ax.step(ts, mean, where="post", color="tab:blue", marker="o", ms=3, label="estimate")
        if true.get(true_key) is not None:
            ax.axhline(float(true[true_key]), color="0.3", ls=":", label="truth")
        ax.set_xlabel("time (s)")
        ax.set_title(label)
    axes[0].legend(fontsize=7, loc="best")
    if not history:
        axes[1].text(0.5, 0.5, "no estimate in this session", ha="center", transform=axes[1].transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


PANELS = {"tip_path": panel_tip_path, "orientation": panel_orientation, "error": panel_error,
          "indentation": panel_indentation, "states": panel_states, "mechanics": panel_mechanics}


def recording_state(rec: Recording) -> str:
    """complete; interrupted by a signal at t (closed); or truncated at t (killed: read up to its last chunk)."""
    if rec.truncated:
        return f"truncated at t = {rec.end_s():.3f} s: {rec.problem}"
    stop = rec.interrupt
    if stop is not None:
        return f"interrupted by {stop.get('signal')} at t = {float(stop.get('t_s', 0.0)):.3f} s (closed)"
    return "complete" if rec.complete else "closed without completing (the run raised)"


def summary_rows(rec: Recording) -> list[tuple[str, str]]:
    """The report's summary table: what the session was and how it went."""
    s = session_series(rec)
    meta, summ = s["meta"], s["summary"] or {}
    truth = summ.get("truth") or {}
    d_primes = [st["d_prime"] for st in s["steps"] if st["d_prime"] is not None]

    def f(v: Any, fmt: str = "{:.2f}") -> str:
        return "–" if v is None else fmt.format(v) if isinstance(v, (int, float)) else str(v)

    return [
        ("file", str(rec.path)),
        ("recording", recording_state(rec)),
        ("seed / scenario", f"{meta.get('seed')} / {meta.get('scenario') or 'drawn from the seed'}"),
        ("controller / gains", f"{meta.get('controller')} {meta.get('gains') or ''}"),
        ("estimator", f(meta.get("estimator"))),
        ("target", f"{_deg(s['target_rad']):.1f}°"),
        ("outcome", "reached" if summ.get("reached") else f"fault: {summ['fault']}" if summ.get("fault")
         else "not reached" if summ else "unknown (no end record)"),
        ("states", " → ".join(p["state"] for _, p in s["states"])),
        ("cycles / steps", f"{f(summ.get('cycles'), '{}')} / {len(s['steps'])}"),
        ("final error (vision / truth)", f"{f(summ.get('final_error_deg'))}° / {f(truth.get('final_error_deg'))}°"),
        ("max d' / total d'", f"{f(max(d_primes, default=None))} µm / {f(sum(d_primes) if d_primes else None)} µm"),
        ("max deformation (truth)", f"{f(truth.get('max_deformation_um'))} µm"),
        ("estimated E / μI / μH", f"{f(summ.get('estimated_young_modulus_kpa'))} ± "
         f"{f(summ.get('estimated_young_modulus_kpa_sd'))} kPa / {f(summ.get('estimated_mu_injection'), '{:.3f}')} / "
         f"{f(summ.get('estimated_mu_holding'), '{:.3f}')}"),
        ("bench time", f"{s['end_s']:.2f} s"),
        ("messages", ", ".join(f"{k} {v}" for k, v in sorted(rec.topics.items()))),
        ("software", f(meta.get("software_version"))),
    ]


def write_report(recording: str | Path | Recording, out_dir: str | Path) -> dict[str, Path]:
    """Draw every panel of one recording into `out_dir` (created); {panel: PNG path}."""
    rec = recording if isinstance(recording, Recording) else read_recording(recording)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = session_series(rec)
    paths = {}
    for name, draw in PANELS.items():
        path = out / f"{name}.png"
        draw(s, path)
        paths[name] = path
    return paths

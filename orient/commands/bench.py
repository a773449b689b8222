"""The project's performance figures, each beside its reference (a benchmark, never a test).

Aggregates the measuring functions of the `benchmarks` package (installed with orient) with small repeat counts:
per-frame vision time by stage at full frame size (reference 33 ms for 30 frames/s; the
paper's detection 0.2 s on a GTX 1080), camera emulator frames per second, serial round
trip per command on each port beside the wire time at its baud rate, a whole emulated
orientation (simulated s, wall s, their ratio), recording overhead. Figures are medians of
repeated runs with their spread (p10–p90 from 10 samples up, min–max below). A benchmark
module that is missing (or cannot run here, e.g. without the vision model) is reported as
"not available" with the reason; nothing here fails on a time. `--quick` is for CI: it
checks that the benchmarks run, with figures too noisy to quote.
Exit status: 0 measured (some may be "not available"), 2 bad usage.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import statistics
import sys
import time
from typing import Any, Callable, Sequence

from orient.errors import InputError

EXAMPLE = "orient bench --quick --only camera,serial --json"
SEED = 2_000_000
RUN_SEED = 6  # whole runs: the seed the end-to-end tests use (polar body in focus at the start)


class NotAvailable(Exception):
    """A benchmark that cannot run here (module missing, no model, ...), with the reason."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="tiny repeat counts: does every benchmark run (CI)")
    parser.add_argument("--only", default=None, help=f"comma-separated subset of: {', '.join(BENCHMARKS)}")
    parser.add_argument("--seed", type=int, default=SEED, help="seed of the emulated frames and runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON document")


def spread(values: Sequence[float]) -> dict[str, Any]:
    """Median and spread of repeated measurements: p10–p90 from 10 values up, else min–max."""
    v = sorted(float(x) for x in values)
    if not v:
        return {"median": None, "lo": None, "hi": None, "spread": None, "n": 0}
    if len(v) >= 10:
        q = statistics.quantiles(v, n=10)
        return {"median": statistics.median(v), "lo": q[0], "hi": q[-1], "spread": "p10–p90", "n": len(v)}
    return {"median": statistics.median(v), "lo": v[0], "hi": v[-1], "spread": "min–max", "n": len(v)}


def row(figure: str, unit: str, reference: str, stats: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    r = {"figure": figure, "unit": unit, "reference": reference}
    r.update(stats or {"median": None, "lo": None, "hi": None, "spread": None, "n": 0})
    r.update(extra)
    return r


def load_benchmark(name: str):
    """`benchmarks.<name>` (a package of the distribution, installed with orient); NotAvailable when it is not there."""
    try:
        return importlib.import_module(f"benchmarks.{name}")
    except ModuleNotFoundError as exc:
        if exc.name in (f"benchmarks.{name}", "benchmarks"):
            raise NotAvailable(f"benchmarks/{name}.py is not in this tree") from exc
        raise


def call(fn: Callable, **candidates: Any) -> Any:
    """Call a measuring function with those of the candidate arguments it accepts."""
    params = inspect.signature(fn).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return fn(**candidates)
    return fn(**{k: v for k, v in candidates.items() if k in params})


# --- one function per figure group ------------------------------------------------


def bench_vision(quick: bool, seed: int) -> list[dict]:
    """Per-frame vision time by stage, and the whole frame in detection and tracking mode (benchmarks/bench_vision.py)."""
    frames = 3 if quick else 20
    ref = "< 33 ms (30 frames/s); paper: detection 200 ms (i7 + GTX 1080)"
    module = load_benchmark("bench_vision")
    try:
        times = module.measure(frames=frames, seed=seed, threads=1)
    except Exception as exc:  # noqa: BLE001 - no model yet: say so
        raise NotAvailable(f"vision pipeline cannot run ({type(exc).__name__}: {exc})") from exc
    rows = []
    for k, v in times.items():
        if k.startswith("whole frame"):
            mode = k.split(", ", 1)[1]
            rows.append(row(f"vision, whole frame 1296×966 ({mode} mode, 1 thread)", "ms", ref, spread(v)))
        else:
            rows.append(row(f"vision stage: {k}", "ms", "", spread(v)))
    return rows


def bench_camera(quick: bool, seed: int) -> list[dict]:
    module = load_benchmark("bench_render")
    frames, repeats = (10, 2) if quick else (60, 5)
    fps = [module.bench_render(frames, seed + k) for k in range(repeats)]
    rows = [row(f"camera emulator, full-size frames ({frames} per repeat)", "frames/s", "≥ 30 (camera rate)",
                spread(fps))]
    if hasattr(module, "bench_bench"):
        ratio = [module.bench_bench(frames, seed + k) for k in range(repeats)]
        rows.append(row("emulated bench (physics + a frame per 1/30 s)", "sim s / wall s", "≥ 1 (real time)",
                        spread(ratio)))
    return rows


def bench_serial(quick: bool, seed: int) -> list[dict]:
    module = load_benchmark("bench_serial")
    results = call(module.measure, repeats=20 if quick else 200)
    rows = []
    for port, r in results.items():
        rows.append(row(f"serial round trip, {port} `{r['command']}` at {r['baud']} baud", "ms",
                        f"wire {r['wire_ms']:.2f} ms", {"median": r["round_trip_ms_median"],
                                                        "lo": r["round_trip_ms_p10"], "hi": r["round_trip_ms_p90"],
                                                        "spread": "p10–p90", "n": r["repeats"]},
                        wire_ms=r["wire_ms"]))
    return rows


def bench_serial_prior(quick: bool, seed: int) -> list[dict]:
    module = load_benchmark("bench_serial_prior")
    results = call(module.measure, repeats=20 if quick else 300)
    return [row(f"stage: {r['case']} at {r['baud']} baud", "ms", f"wire {r['wire_ms']:.2f} ms",
                {"median": r["median_ms"], "lo": r["p10_ms"], "hi": r["p90_ms"], "spread": "p10–p90",
                 "n": r["repeats"]}, wire_ms=r["wire_ms"]) for r in results]


def bench_run(quick: bool, seed: int) -> list[dict]:
    repeats = 1 if quick else 3
    try:
        module = load_benchmark("bench_run")
    except NotAvailable:
        module = None
    if module is not None and hasattr(module, "measure"):
        return generic_rows(call(module.measure, repeats=repeats, seed=RUN_SEED, quick=quick), unit="",
                            reference="sim s / wall s > 1: faster than real time")
    # no bench_run.measure: time whole orientations here, through the library entry point
    from orient.orchestrator import run_emulated

    sims, walls, faults = [], [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        s = run_emulated(RUN_SEED + k)
        walls.append(time.perf_counter() - t0)
        sims.append(float(s["sim_time_s"]))
        if s["fault"]:
            faults.append(s["fault"])
    if all(x == 0.0 for x in sims):
        raise NotAvailable(f"every run faulted before the bench moved ({faults[0] if faults else 'no time'})")
    note = {"faults": faults} if faults else {}
    return [row(f"whole emulated orientation (seed {RUN_SEED}+): simulated time", "s", "paper: 10–15 s per oocyte", spread(sims), **note),
            row("whole emulated orientation: wall time (bench up to summary)", "s", "", spread(walls)),
            row("whole emulated orientation: sim s / wall s", "×", "> 1: faster than real time",
                spread([a / b for a, b in zip(sims, walls)]))]


def bench_recording(quick: bool, seed: int) -> list[dict]:
    module = load_benchmark("bench_recording")
    if not hasattr(module, "measure"):
        raise NotAvailable("benchmarks/bench_recording.py has no measure()")
    configs = ("default",) if quick else ("default", "reference")
    rows = []
    for frames in configs:
        r = call(module.measure, seed=RUN_SEED, controller="lqr", repeats=1 if quick else 3, frames=frames, quick=quick)
        if not isinstance(r, dict) or "wall_plain_s" not in r:
            rows += generic_rows(r, unit="", reference="overhead: the less the better")
            continue
        n = r.get("repeats")
        lo_p, hi_p = (r.get("spread_plain_s") or [None, None])[:2]
        lo_r, hi_r = (r.get("spread_recorded_s") or [None, None])[:2]
        tag = f"recording ({frames} frames, seed {RUN_SEED}, truth stand-in for vision)"
        rows += [
            row(f"{tag}: run wall time without recording", "s", "", {"median": r["wall_plain_s"], "lo": lo_p,
                "hi": hi_p, "spread": "min–max" if lo_p is not None else None, "n": n}),
            row(f"{tag}: run wall time with recording", "s", "", {"median": r["wall_recorded_s"], "lo": lo_r,
                "hi": hi_r, "spread": "min–max" if lo_r is not None else None, "n": n}),
            row(f"{tag}: overhead (median difference)", "%", "the less the better",
                {"median": r.get("overhead_pct"), "lo": None, "hi": None, "spread": None, "n": n}),
            row(f"{tag}: recorder's own time", "% of run", "", {"median": r.get("recorder_own_pct"), "lo": None,
                "hi": None, "spread": None, "n": n}),
            row(f"{tag}: file size per simulated second", "kB/s", "", {"median": r.get("kb_per_sim_s"), "lo": None,
                "hi": None, "spread": None, "n": n}),
        ]
    return rows


BENCHMARKS: dict[str, Callable[[bool, int], list[dict]]] = {
    "vision": bench_vision,
    "camera": bench_camera,
    "serial": bench_serial,
    "serial_prior": bench_serial_prior,
    "run": bench_run,
    "recording": bench_recording,
}


def generic_rows(result: Any, *, unit: str, reference: str) -> list[dict]:
    """Rows from a measuring function whose result shape this command does not know in detail.

    Each dict (under a key, or in a list) is one figure: its median from a key containing
    'median', its spread from p10/p90 or min/max keys, its reference from 'reference' or
    'wire_ms'; a flat dict of numbers gives one figure per number.
    """
    items: list[tuple[str, Any]]
    if isinstance(result, dict):
        items = list(result.items())
    elif isinstance(result, (list, tuple)):
        items = [(str(r.get("case") or r.get("name") or r.get("figure") or i) if isinstance(r, dict) else str(i), r)
                 for i, r in enumerate(result)]
    else:
        return [row("result", unit, reference, {"median": result, "lo": None, "hi": None, "spread": None, "n": 1})]
    rows = []
    for name, value in items:
        if isinstance(value, dict):
            med = next((value[k] for k in value if "median" in k and isinstance(value[k], (int, float))), None)
            lo = next((value[k] for k in value if ("p10" in k or k.startswith("min")) and isinstance(value[k], (int, float))), None)
            hi = next((value[k] for k in value if ("p90" in k or k.startswith("max")) and isinstance(value[k], (int, float))), None)
            ref = value.get("reference") or (f"wire {value['wire_ms']:.2f} ms" if "wire_ms" in value else reference)
            u = value.get("unit") or next((k.rsplit("_", 1)[-1] for k in value if "median" in k), unit)
            if med is None:
                for k, v in value.items():
                    if isinstance(v, (int, float)) and not isinstance(v, bool):
                        rows.append(row(f"{name}: {k}", "", reference, {"median": v, "lo": None, "hi": None,
                                                                        "spread": None, "n": 1}))
                continue
            rows.append(row(str(name), u, str(ref), {"median": med, "lo": lo, "hi": hi,
                                                     "spread": "p10–p90" if lo is not None and "p10" in str(value) else
                                                     ("min–max" if lo is not None else None),
                                                     "n": value.get("repeats") or value.get("n")}))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            rows.append(row(str(name), unit, reference, {"median": value, "lo": None, "hi": None, "spread": None,
                                                         "n": 1}))
    return rows


def measure_all(names: Sequence[str], quick: bool, seed: int,
                on_start: Callable[[str], None] | None = None) -> dict[str, dict]:
    """Every named benchmark: its rows, or `available: false` with the reason (never raises)."""
    out: dict[str, dict] = {}
    for name in names:
        if on_start is not None:
            on_start(name)
        t0 = time.perf_counter()
        try:
            out[name] = {"available": True, "rows": BENCHMARKS[name](quick, seed)}
        except NotAvailable as exc:
            out[name] = {"available": False, "reason": str(exc), "rows": []}
        except Exception as exc:  # noqa: BLE001 - a broken benchmark is reported, the others still run
            out[name] = {"available": False, "reason": f"failed: {type(exc).__name__}: {exc}", "rows": []}
        out[name]["wall_s"] = time.perf_counter() - t0
    return out


def _num(v: Any) -> str:
    if v is None:
        return "–"
    v = float(v)
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def format_table(results: dict[str, dict]) -> str:
    header = ["benchmark", "figure", "median", "spread", "unit", "n", "reference"]
    rows = []
    for name, r in results.items():
        if not r["available"]:
            reason = r["reason"] if len(r["reason"]) <= 90 else r["reason"][:87] + "..."
            rows.append([name, "not available", "", "", "", "", reason])
            continue
        for x in r["rows"]:
            single = (x.get("n") or 0) < 2
            sp = "" if x.get("lo") is None or single else f"{_num(x['lo'])}–{_num(x['hi'])} ({x['spread']})"
            rows.append([name, x["figure"], _num(x.get("median")), sp, x.get("unit") or "", str(x.get("n") or ""),
                         x.get("reference") or ""])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    return "\n".join([line(header), "| " + " | ".join("-" * w for w in widths) + " |", *[line(r) for r in rows]])


def run(args: argparse.Namespace) -> int:
    from orient.commands.experiment import machine_description

    names = list(BENCHMARKS) if not args.only else [n.strip() for n in args.only.split(",") if n.strip()]
    bad = [n for n in names if n not in BENCHMARKS]
    if bad or not names:
        raise InputError(f"--only {args.only!r}: choose from {', '.join(BENCHMARKS)}")
    tty = sys.stderr.isatty()

    def on_start(name: str) -> None:
        if tty:
            print(f"measuring {name} ...", file=sys.stderr, flush=True)

    print(f"seed {args.seed}", file=sys.stderr)
    results = measure_all(names, args.quick, args.seed, on_start)
    doc = {"seed": args.seed, "quick": args.quick, "machine": machine_description(), "benchmarks": results}
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    print(format_table(results), file=sys.stderr)
    print(f"measured on {doc['machine']}{' (quick: figures too noisy to quote)' if args.quick else ''}",
          file=sys.stderr)
    return 0

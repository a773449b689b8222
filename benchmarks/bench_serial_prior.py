"""Prior stage round trips on the emulated ProScan, beside the wire time at the baud rate.

Three figures, each the median and p10–p90 of repeated runs, in wall milliseconds:
- `PX` raw over the transport on the wall clock (pty + emulator thread + pyserial);
- `PriorStage.position()` (`PS`, with its resynchronising discard and reply parsing);
- `PX` on the simulated clock with the wiring module's exact settling (the cost of
  determinism per exchange).
Wire time is what the bytes alone would take on a real 8N1 line: bytes × 10 / baud.

    python -m benchmarks.bench_serial_prior [--repeats 300] [--baud 9600] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from typing import Callable

from firmware_emulator.clock import RealTimeScheduler, SimClock
from firmware_emulator.prior_proscan import ProScanFirmware
from firmware_emulator.pty_port import DeviceServer
from rig.clock import WallClock
from rig.emulated import connect_emulated_port
from rig.stage import PriorStage
from rig.transport import SerialTransport


def _time(fn: Callable[[], bytes | object], repeats: int) -> tuple[list[float], object]:
    fn()  # warm-up
    times_ms = []
    result: object = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times_ms.append((time.perf_counter() - start) * 1e3)
    return times_ms, result


def _summary(label: str, times_ms: list[float], wire_bytes: int, baud: int) -> dict:
    q = statistics.quantiles(times_ms, n=10)
    return {"case": label, "median_ms": statistics.median(times_ms), "p10_ms": q[0], "p90_ms": q[-1],
            "wire_ms": wire_bytes * 10 / baud * 1e3, "repeats": len(times_ms), "baud": baud}


def measure(repeats: int = 300, baud: int = 9600) -> list[dict]:
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        scheduler = RealTimeScheduler()
        server = DeviceServer("stage", ProScanFirmware(scheduler), link_dir=tmp)
        try:
            with SerialTransport(server.path, name="stage", baudrate=baud, clock=WallClock()) as t:
                def px() -> bytes:
                    t.write(b"PX\r")
                    return t.read_until(b"\r")

                times, reply = _time(px, repeats)
                results.append(_summary("PX raw, wall clock", times, 3 + len(reply), baud))
                stage = PriorStage(t)
                times, _ = _time(stage.position, repeats)
                results.append(_summary("PriorStage.position (PS)", times, 3 + len(b"0,0\r"), baud))
        finally:
            server.close()
            scheduler.close()

        clock = SimClock()
        server = DeviceServer("stage-sim", ProScanFirmware(clock), link_dir=tmp)
        try:
            t = connect_emulated_port(server, clock, name="stage", baudrate=baud)

            def px_sim() -> bytes:
                t.write(b"PX\r")
                return t.read_until(b"\r")

            times, reply = _time(px_sim, repeats)
            results.append(_summary("PX raw, SimClock exact", times, 3 + len(reply), baud))
            t.close()
        finally:
            server.close()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--baud", type=int, default=9600)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = measure(args.repeats, args.baud)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"{'case':28s} {'median ms':>10s} {'p10–p90 ms':>16s} {'wire ms':>8s}  (baud {args.baud}, "
          f"{args.repeats} repeats)", file=sys.stderr)
    for r in results:
        print(f"{r['case']:28s} {r['median_ms']:10.3f} {r['p10_ms']:7.3f}–{r['p90_ms']:<8.3f} {r['wire_ms']:8.3f}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Serial round trip of a typical command on each emulated port, beside the wire time at its baud rate.

The wire time is what the bytes alone would take on a real line: bytes × 10 bits / baud
(8N1). The round trip here goes driver → pty → emulator → pty → driver in wall time, so
the difference is the stack's own overhead.

    python -m benchmarks.bench_serial [--repeats 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from rig.clock import WallClock
from rig.emulated import real_time_scheduler, serve_devices
from rig.transport import SerialTransport

# port: (baud, request, reply terminator, how many terminators end the reply)
TYPICAL = {
    "stage": (9600, b"PX\r", b"\r", 1),
    "holding": (38400, b"2 pos\r\n", b"\n", 3),  # echo line, prepended terminator, reply line
    "injection": (38400, b"2 st\r\n", b"\n", 3),
    "pump": (19200, b"DIA\r", b"\x03", 1),
}


def measure(repeats: int = 200) -> dict[str, dict]:
    scheduler = real_time_scheduler()
    servers = serve_devices(scheduler)
    results: dict[str, dict] = {}
    try:
        for name, (baud, request, terminator, count) in TYPICAL.items():
            with SerialTransport(servers[name].path, name=name, baudrate=baud, clock=WallClock()) as t:
                # the pump's first command after power-up gets the reset alarm: take it now
                t.write(request)
                time.sleep(0.05)
                t.discard_input()
                times_ms, reply_bytes = [], 0
                for _ in range(repeats):
                    start = time.perf_counter()
                    t.write(request)
                    reply = b"".join(t.read_until(terminator) for _ in range(count))
                    times_ms.append((time.perf_counter() - start) * 1e3)
                    reply_bytes = len(reply)
                wire_ms = (len(request) + reply_bytes) * 10 / baud * 1e3
                q = statistics.quantiles(times_ms, n=10)
                results[name] = {
                    "command": request.decode("latin-1").strip(),
                    "baud": baud,
                    "round_trip_ms_median": statistics.median(times_ms),
                    "round_trip_ms_p10": q[0],
                    "round_trip_ms_p90": q[-1],
                    "wire_ms": wire_ms,
                    "repeats": repeats,
                }
    finally:
        for server in servers.values():
            server.close()
        scheduler.close()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = measure(args.repeats)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"{'port':10s} {'command':8s} {'baud':>6s} {'median ms':>10s} {'p10–p90 ms':>14s} {'wire ms':>8s}", file=sys.stderr)
    for name, r in results.items():
        print(
            f"{name:10s} {r['command']:8s} {r['baud']:6d} {r['round_trip_ms_median']:10.3f} "
            f"{r['round_trip_ms_p10']:6.3f}–{r['round_trip_ms_p90']:<7.3f} {r['wire_ms']:8.3f}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

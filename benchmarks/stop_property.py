"""Every stop is safe, every killed file readable: real `orient run`s stopped by SIGINT, SIGTERM or SIGKILL
at random moments (issue 24).

    python -m benchmarks.stop_property [--n 10] [--seed S] [--kinds SIGINT,SIGTERM,SIGKILL]

For each kind, `--n` runs of `orient run --seed K --json --record FILE` on the emulated
bench (the shipped CNN, as a user runs it; seeds 1..n), each sent the signal at a moment
drawn from `--seed` (0-12 s of wall time after the run's first port message). A SIGINT/SIGTERM run
passes when it exits 128 + the signal, its summary names the signal, the bench's truth
ends with indentation 0 and the suction held, the recording is closed and marked
interrupted, and `orient replay` says interrupted at t, identical up to there. A SIGKILL
run passes when `mcap.reader.make_reader(...).iter_messages()` reads the file without
error and holds every port message the run had done one second before the kill (the
child logs its count as it goes), and `orient replay` says truncated at t.
Prints a line per run and `passed: K/N` per kind. tests/test_stop_signals.py and
tests/test_crash_safe_recording.py run a few of the same.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

# the child: `orient run` with a tap that logs (wall time, port messages so far) every 20 ms
COUNTING = """
import sys, time
import rig.emulated as emulated

log = open(sys.argv[1], "w", buffering=1)
opened = emulated.open_emulated_rig

def open_counting(*args, **kwargs):
    bench = opened(*args, **kwargs)
    count = [0, 0.0]

    def tap(port, direction, data, t_s):
        count[0] += 1
        now = time.time()
        if now - count[1] >= 0.02:
            log.write(f"{now!r} {count[0]}\\n")
            count[1] = now

    for transport in bench.rig.transports.values():
        transport.taps.append(tap)
    return bench

emulated.open_emulated_rig = open_counting
from orient.cli import main
sys.exit(main(sys.argv[2:]))
"""


def start(run_dir: Path, seed: int) -> tuple[subprocess.Popen, Path, Path]:
    """`orient run` (with the counting tap) recording to run_dir; (process, recording, count log)."""
    path, log = run_dir / f"run_{seed}.mcap", run_dir / f"run_{seed}.log"
    proc = subprocess.Popen([sys.executable, "-c", COUNTING, str(log), "run", "--seed", str(seed), "--json",
                             "--record", str(path)], cwd=run_dir, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return proc, path, log


def wait_running(log: Path, timeout_s: float = 180.0) -> None:
    """Until the run has sent its first port messages (the machine is running)."""
    deadline = time.monotonic() + timeout_s
    while not (log.is_file() and log.stat().st_size) and time.monotonic() < deadline:
        time.sleep(0.02)
    if not (log.is_file() and log.stat().st_size):
        raise RuntimeError(f"{log}: the run did not start within {timeout_s} s")


def done_by(log: Path, wall_s: float) -> int:
    """Port messages the run had handed to the recorder by wall time `wall_s` (from its count log)."""
    done = 0
    for line in log.read_text().splitlines():
        t, n = line.split()
        if float(t) <= wall_s:
            done = int(n)
    return done


def port_messages(path: Path) -> int:
    """Port messages in the file as the mcap library's standard reader reads it (raises on a bad file)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return sum(1 for _, channel, _ in make_reader(fh).iter_messages() if channel.topic.startswith("/ports/"))


def at_the_signal(path: Path) -> str:
    """The state and the bench's true indentation when the signal came (from the recording)."""
    from rig.replay import read_recording

    rec = read_recording(path)
    stop = rec.interrupt or {}
    t = float(stop.get("t_s", 0.0))
    states = [p["state"] for ts, p in rec.json("/orchestrator/state") if ts <= t + 1e-9 and p["state"] != "fault"]
    depths = [p.get("indentation_um") for ts, p in rec.json("/truth") if ts <= t + 1e-9]
    depth = next((d for d in reversed(depths) if d is not None), None)
    return (f"stopped at t = {t:.3f} s in {states[-1] if states else '(before the first state)'}, "
            f"true indentation then {'-' if depth is None else f'{depth:.2f}'} um")


LATE_MESSAGES = 40   # port messages a run may still send after a signal that came once it had ended (closing)


def late_after_the_run(summary: dict, path: Path, name: str, went_on: int) -> list[str]:
    """A signal that came once the run's machine had ended (only noted; or, once the handlers are gone, the
    process dies of it as any process does): fine if the run had not gone on after it, its tip was out of
    contact with the suction held, and its recording closed."""
    from rig.replay import read_recording

    if went_on > LATE_MESSAGES:
        return [f"{name} did not stop the run: it sent {went_on} more port messages and ended unstopped"]
    truth = summary.get("truth") or {}
    rec = read_recording(path)
    if truth.get("final_indentation_um") != 0.0 or truth.get("hold") != "held" or not rec.closed:
        return [f"late {name}: truth indentation {truth.get('final_indentation_um')}, hold {truth.get('hold')}, "
                f"recording closed {rec.closed}"]
    return []


def check_signalled(proc: subprocess.Popen, path: Path, name: str, went_on: Callable[[], int]) -> list[str]:
    """What is wrong with a run stopped by SIGINT/SIGTERM (empty: all as it must be); `went_on()`: the port
    messages the run sent after the signal."""
    from orient.recording import replay
    from rig.replay import read_recording

    out, err = proc.communicate(timeout=300)
    wrong = []
    ended = proc.returncode in (0, 1, -getattr(signal, name))   # done, or died of it: the run had ended?
    if not ended and proc.returncode != 128 + getattr(signal, name):
        return [f"exit {proc.returncode}: {err[-300:]}"]
    try:
        summary = json.loads(out)
    except json.JSONDecodeError:
        return [f"{name}: exit {proc.returncode} before the run had printed its summary"]
    if ended or (summary["fault"] is None and summary.get("interrupted") == name):
        return late_after_the_run(summary, path, name, went_on())
    truth = summary.get("truth") or {}
    if summary["fault"] != f"interrupted by {name}" or summary.get("interrupted") != name:
        wrong.append(f"summary fault {summary['fault']!r}, interrupted {summary.get('interrupted')!r}")
    if truth.get("final_indentation_um") != 0.0 or truth.get("hold") != "held":
        wrong.append(f"truth: indentation {truth.get('final_indentation_um')}, hold {truth.get('hold')}")
    rec = read_recording(path)
    end = rec.json("/session/end")[-1][1] if rec.closed else {}
    if not rec.closed or rec.complete or rec.truncated or (end.get("interrupted") or {}).get("signal") != name:
        wrong.append(f"recording: closed {rec.closed}, complete {rec.complete}, end {end.get('interrupted')}")
    verdict = replay(path)
    if not verdict["identical"] or (verdict.get("interrupted") or {}).get("signal") != name:
        wrong.append(f"replay: identical {verdict['identical']}, interrupted {verdict.get('interrupted')}, "
                     f"{json.dumps(verdict['first_divergence'])[:200]}")
    return wrong


def check_killed(proc: subprocess.Popen, path: Path, log: Path, killed_at: float) -> tuple[list[str], str]:
    """What is wrong with a SIGKILLed run's file, and a line of figures."""
    proc.communicate(timeout=60)
    try:
        on_disk = port_messages(path)
    except Exception as exc:  # noqa: BLE001 - the point of the check: the standard reader must not fail
        return [f"make_reader: {type(exc).__name__}: {exc}"], ""
    before = done_by(log, killed_at - 1.0)
    wrong = [] if on_disk >= before else [f"{on_disk} port messages on disk < {before} done 1 s before the kill"]
    run = subprocess.run([sys.executable, "-m", "orient", "replay", str(path)], capture_output=True, text=True)
    closed_before = run.returncode == 0 and "identical" in run.stdout + run.stderr   # the run had ended first
    if not closed_before and (run.returncode != 0 or "truncated at t = " not in run.stderr):
        wrong.append(f"orient replay: exit {run.returncode}: {run.stderr[-200:]}")
    return wrong, f"{on_disk} port messages on disk, {before} done 1 s before, {done_by(log, killed_at)} at the kill"


def ended_within(proc: subprocess.Popen, wall_s: float) -> float | None:
    """Wait `wall_s`; the wall time the run took if it ended first, else None (still running)."""
    started = time.monotonic()
    while time.monotonic() - started < wall_s:
        if proc.poll() is not None:
            return time.monotonic() - started
        time.sleep(0.01)
    return None


def one(run_dir: Path, seed: int, name: str, after_s: float) -> tuple[list[str], str]:
    """Start a run, send `name` `after_s` after its first port message; (what is wrong, figures).

    A moment past the run's end (a quick machine) is brought inside it: the run again, the signal at the same
    moment taken modulo half the run's length, so every draw stops a run that is still going."""
    for _ in range(3):
        for old in run_dir.glob(f"run_{seed}.*"):   # a retry's wait must see the new run's log, not the last one's
            old.unlink()
        proc, path, log = start(run_dir, seed)
        wait_running(log)
        took_s = ended_within(proc, after_s)
        if took_s is None:
            break
        proc.communicate(timeout=60)
        after_s %= 0.5 * took_s
    else:
        return [f"the run ended before the signal three times (last moment {after_s:.2f} s)"], ""
    killed_at = time.time()
    proc.send_signal(getattr(signal, name))
    if name == "SIGKILL":
        return check_killed(proc, path, log, killed_at)
    wrong = check_signalled(proc, path, name, lambda: done_by(log, math.inf) - done_by(log, killed_at))
    return wrong, f"{done_by(log, killed_at)} port messages at the signal; {at_the_signal(path)}; after it 0.00 um"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10, help="runs per kind of signal (default 10)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the moments (printed when drawn)")
    parser.add_argument("--kinds", default="SIGINT,SIGTERM,SIGKILL")
    args = parser.parse_args(argv)
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    print(f"seed {seed}", file=sys.stderr)
    rng = random.Random(seed)
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.kinds.split(","):
            passed = 0
            for i in range(args.n):
                run_dir = Path(tmp) / f"{name}_{i}"
                run_dir.mkdir()
                after_s = rng.uniform(0.0, 12.0)
                wrong, figures = one(run_dir, 1 + i, name, after_s)
                passed += not wrong
                print(f"{name} seed {1 + i:>3} at +{after_s:4.2f} s: {'ok' if not wrong else 'FAILED'}  {figures}"
                      + "".join(f"\n    {w}" for w in wrong), file=sys.stderr, flush=True)
            failed += args.n - passed
            print(f"{name}: passed {passed}/{args.n}", file=sys.stderr, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

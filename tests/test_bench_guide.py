"""docs/bench.md runs as written: its commands, in order, against `orient emulate`, print what it pastes.

The guide's ```console blocks hold `$ command` lines and the output each prints (stdout
and stderr together; `...` stands for any text, on a line of its own for any lines);
its ```toml blocks whose first line is `# PATH` are files the reader saves. Commands
ending in `&` are started in the background (`orient emulate`) and stopped at the end.
`/tmp/bench` becomes a fresh temporary folder, and the output is compared after putting
`/tmp/bench` back.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "bench.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def guide_steps(text: str) -> list[tuple[str, str, list[str]]]:
    """("file", path, lines) and ("run", command, expected output lines), in the guide's order."""
    steps: list[tuple[str, str, list[str]]] = []
    for lang, body in FENCE.findall(text):
        lines = body.splitlines()
        if lang == "toml" and lines and lines[0].startswith("# /"):
            steps.append(("file", lines[0][2:].strip(), lines))
        elif lang == "console":
            for line in lines:
                if line.startswith("$ "):
                    steps.append(("run", line[2:], []))
                elif steps and steps[-1][0] == "run":
                    steps[-1][2].append(line)
    return steps


def _pattern(line: str) -> re.Pattern:
    return re.compile(".*".join(re.escape(part) for part in line.split("...")))


def output_matches(expected: list[str], actual: list[str]) -> bool:
    """Exactly the expected lines; with a `...` line, the others in order with anything between."""
    if "..." not in expected:
        return len(expected) == len(actual) and all(_pattern(e).fullmatch(a) for e, a in zip(expected, actual))
    i = 0
    for e in (e for e in expected if e != "..."):
        pattern = _pattern(e)
        while i < len(actual) and not pattern.fullmatch(actual[i]):
            i += 1
        if i == len(actual):
            return False
        i += 1
    return True


def _die_with_the_test() -> None:
    """In the background command's process (before exec): SIGTERM when the test's process goes, so that a
    killed pytest leaves no `orient emulate` serving ptys behind (Linux prctl PR_SET_PDEATHSIG; a no-op elsewhere)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _wait_for_links(folder: Path, timeout_s: float = 90.0, camera: bool = False) -> None:
    deadline = time.monotonic() + timeout_s
    names = ("stage", "holding", "injection", "pump") + (("camera",) if camera else ())
    while not all((folder / name).exists() for name in names):
        if time.monotonic() > deadline:
            raise AssertionError(f"orient emulate made no links in {folder} within {timeout_s} s")
        time.sleep(0.2)


def test_the_guide_runs_as_written(tmp_path) -> None:
    bench = str(tmp_path / "bench")
    env = dict(os.environ, PYTHONPATH=str(ROOT), PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    steps = guide_steps(GUIDE.read_text())
    assert [s[1].split()[1] for s in steps if s[0] == "run"][:2] == ["emulate", "check"]
    background: list[subprocess.Popen] = []
    try:
        for kind, what, lines in steps:
            if kind == "file":
                path = Path(what.replace("/tmp/bench", bench))
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text("\n".join(lines).replace("/tmp/bench", bench) + "\n")
                continue
            command = what.replace("/tmp/bench", bench)
            if command.endswith("&"):
                background.append(subprocess.Popen(["bash", "-c", "exec " + command[:-1]], cwd=ROOT, env=env,
                                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                                   start_new_session=True, preexec_fn=_die_with_the_test))
                link_dir = re.search(r"--link-dir (\S+)", command)  # the links of the bench it serves, and its camera
                _wait_for_links(Path(link_dir.group(1)) if link_dir else Path(bench), camera=link_dir is not None)
                continue
            done = subprocess.run(["bash", "-c", command], cwd=ROOT, env=env, capture_output=True, text=True,
                                  timeout=300)
            actual = (done.stderr + done.stdout).replace(bench, "/tmp/bench").splitlines()
            assert output_matches(lines, actual), f"$ {what}\nexpected:\n" + "\n".join(lines) + \
                "\ngot:\n" + "\n".join(actual)
            if 'echo "exit' not in command:
                assert done.returncode == 0, f"$ {what}: exit {done.returncode}\n{done.stderr}"
    finally:
        for proc in background:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)


def test_the_walk_sees_a_wrong_line() -> None:
    """The comparison can fail: a changed figure, a missing line, a line out of order."""
    actual = ["seed 5", "reached in 2 cycle(s) (10.2 s wall)", "final error 0.04°"]
    assert output_matches(["seed 5", "reached in 2 cycle(s) (...)", "final error 0.04°"], actual)
    assert output_matches(["seed 5", "...", "final error 0.04°"], actual)
    assert not output_matches(["seed 5", "reached in 3 cycle(s) (...)", "final error 0.04°"], actual)
    assert not output_matches(["seed 5", "final error 0.04°"], actual)
    assert not output_matches(["final error 0.04°", "...", "seed 5"], actual)

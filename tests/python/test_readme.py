"""The newcomer's path, literally: the commands of README.md's Quick start, read out of the
README itself and run as written, and the generated usage blocks of the README and docs/
compared with the programs' own --help (tools/docs_help.py)."""

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO, sim_bridge_binary, wait_heartbeat

sys.path.insert(0, str(REPO / "tools"))
import docs_help  # noqa: E402
import readme_command  # noqa: E402


def readme_section(title):
    text = (REPO / "README.md").read_text()
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"README.md has no '## {title}' section"
    return m.group(1)


def sh_blocks(text):
    return [b.strip() for b in re.findall(r"```sh\n(.*?)```", text, re.S)]


def quick_start():
    """The README's two commands, as tools/readme_command.py (and so .ci/run) reads them:
    (the main job, the test command)."""
    return readme_command.quick_start_commands()


def test_ci_runs_the_readme_test_command():
    """.ci/run runs the test command the README gives (it reads it out of the README)."""
    _, test_cmd = quick_start()
    assert test_cmd == "bash tools/test-all.sh"
    ci = (REPO / ".ci" / "run").read_text()
    assert "tools/readme_command.py test" in ci


def test_readme_command_tool_prints_the_quick_start():
    main_job, test_cmd = quick_start()
    for which, want in (("main", main_job), ("test", test_cmd)):
        out = subprocess.run([sys.executable, str(REPO / "tools" / "readme_command.py"), which],
                             capture_output=True, text=True, check=True).stdout.strip()
        assert out == want


def test_readme_sitl_command_brings_sitl_up(smh_dialect, tmp_path):
    """The main job, copied from the README, run in a shell from the repository root: it
    builds (a no-op when built), prints its links and how to connect, and a pymavlink client
    on the port it names hears the vehicle's HEARTBEAT; Ctrl-C stops it cleanly."""
    main_job, _ = quick_start()
    assert "sitl" in main_job
    sim_bridge_binary()  # built once per session, so the command below only checks freshness
    err = open(tmp_path / "stderr.txt", "w+")  # a file: a full stderr pipe would block it
    proc = subprocess.Popen(["bash", "-c", main_job], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=err, text=True, start_new_session=True)
    lines = queue.Queue()
    # A thread reads the lines: select() on a buffered pipe misses lines already buffered.
    threading.Thread(target=lambda: [lines.put(l.rstrip("\n")) for l in proc.stdout],
                     daemon=True).start()
    seen = []
    try:
        deadline = time.monotonic() + 600
        while not any(l.startswith("Ctrl-C stops") for l in seen):
            assert proc.poll() is None, (
                f"`{main_job}` exited {proc.returncode}: {(tmp_path / 'stderr.txt').read_text()[-2000:]}")
            assert time.monotonic() < deadline, f"no connect help within 600 s: {seen}"
            try:
                seen.append(lines.get(timeout=1.0))
            except queue.Empty:
                pass
        assert any("udpin:0.0.0.0:14540" in l for l in seen), seen
        from pymavlink import mavutil
        conn = mavutil.mavlink_connection("udpin:0.0.0.0:14540", source_system=245)
        try:
            hb = wait_heartbeat(conn, timeout=20)
            assert hb is not None, "no HEARTBEAT on the port the README's SITL prints"
        finally:
            conn.close()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, (
        f"Ctrl-C should stop SITL cleanly: {(tmp_path / 'stderr.txt').read_text()[-2000:]}")


def test_usage_blocks_match_the_programs():
    """Every `<!-- help: ... -->` block of the README and docs/ is its program's --help."""
    bin_dir = sim_bridge_binary().parent
    files = docs_help.doc_files()
    problems = [p for f in files for p in docs_help.process(f, bin_dir, write=False)]
    assert not problems, "\n".join(problems) + "\n(regenerate: tools/docs_help.py --write)"


def test_readme_shows_only_commands_that_are_run():
    """Any shell command of the README outside the Quick start is one this test knows to run
    (so the README cannot show a command that no longer works)."""
    text = (REPO / "README.md").read_text()
    rest = text.replace(readme_section("Quick start"), "")
    extra = sh_blocks(rest)
    assert len(text.splitlines()) <= 200, "README.md is over 200 lines: move the manual to docs/"
    for block in extra:
        for cmd in [l for l in block.splitlines() if l.strip() and not l.startswith("#")]:
            assert cmd in README_RUNNABLE, f"README command not run by a test: {cmd}"
            done = subprocess.run(["bash", "-c", README_RUNNABLE[cmd]], cwd=REPO,
                                  capture_output=True, text=True, timeout=900)
            assert done.returncode == 0, f"`{cmd}` failed: {done.stderr[-2000:]}"


# README commands outside the Quick start, and how the test runs each (the same command, or a
# bounded variant of a long-running one).
README_RUNNABLE = {
    "cargo run --release -p sim-bridge -- scenario helix --compare":
        "cargo run --release -p sim-bridge -- scenario helix --compare",
}

"""A command interrupted, as a terminal's Ctrl-C would, once it has forked a helper."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def interrupt_after_fork(cmd, *, cwd, env=None, settle=0.3):
    """Start ``cmd`` in a session of its own, wait until it has a child process, wait
    ``settle`` seconds more, then send SIGINT to its whole process group.

    Returns ``(returncode, stderr, kids)``: ``kids`` the child pids seen, empty when the
    command never forked (it then ran to its end, uninterrupted).
    """
    p = subprocess.Popen(
        cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    children = Path(f"/proc/{p.pid}/task/{p.pid}/children")

    def seen() -> set[int]:
        try:
            return {int(k) for k in children.read_text().split()}
        except OSError:
            return set()

    kids: set[int] = set()
    deadline = time.monotonic() + 120
    try:
        while not kids and p.poll() is None and time.monotonic() < deadline:
            kids |= seen()
            time.sleep(0.02)
        if kids:
            time.sleep(settle)
            kids |= seen()
            os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p.returncode, err, kids


def assert_stopped_cleanly(rc: int, err: str, kids: set[int], out: Path) -> None:
    """What a Ctrl-C after a fork must leave: exit 130 with the interrupted message,
    ``out`` as it was (absent), and none of the forked processes."""
    assert rc == 130, err
    assert "interrupted" in err
    for kid in kids:
        try:
            os.kill(kid, 0)
        except ProcessLookupError:
            continue
        raise AssertionError(f"the forked process {kid} is still there")
    assert not out.exists()

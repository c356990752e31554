"""Ctrl-C lands only where Python code can take it (:mod:`fomas._sigint`).

A ``KeyboardInterrupt`` raised in a callback LLVM makes into numba through ctypes is
dropped there and leaves the compile half done: the command then goes on as if no
Ctrl-C had come, fails with numba's error ("no compiled object yet"), or dies of a
segmentation fault. One raised in a finalizer is
printed and dropped. The command's handler defers both until the code can take them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from fomas._sigint import installed, unsafe

# llvmlite's wrapper of LLVM's functions, and a callback from LLVM through it
_FFI_SRC = """
class Wrapper:
    def __init__(self, cfn):
        self._cfn = cfn

    def __call__(self, *args):
        return self._cfn(*args)
"""
_FFI: dict = {"__name__": "llvmlite.binding.ffi"}
exec(_FFI_SRC, _FFI)  # a stand-in for the module, by its name


def _callback(done: list) -> None:
    os.kill(os.getpid(), signal.SIGINT)
    t = time.monotonic()
    while time.monotonic() - t < 0.2:  # bytecodes: the handler runs here
        pass
    done.append(True)


def _compile(done: list) -> None:
    """A compile whose LLVM call runs a callback, into which a Ctrl-C comes."""
    _FFI["Wrapper"](_callback)(done)


def test_without_the_handler_the_ctrl_c_cuts_through_the_callback():
    # the premise: Python's own handler raises inside the callback
    done: list = []
    with pytest.raises(KeyboardInterrupt):
        _compile(done)
    assert done == []


def test_a_ctrl_c_inside_a_callback_from_llvm_lands_after_it():
    done: list = []
    with installed(), pytest.raises(KeyboardInterrupt):  # noqa: PT012 - a later bytecode
        _compile(done)
        done.append("returned")
        for _ in range(2000):
            time.sleep(0.001)
    assert done == [True, "returned"]  # the callback finished; the interrupt came after
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_unsafe_reads_the_callers_module():
    assert _FFI["Wrapper"](lambda: unsafe(sys._getframe()))()  # called back
    assert _FFI["Wrapper"](lambda: (lambda: unsafe(sys._getframe()))())()  # below one
    assert not unsafe(sys._getframe())
    other = {"__name__": "numba.core.stand_in"}  # numba's own code unwinds as usual
    exec(textwrap.dedent(_FFI_SRC), other)
    assert not other["Wrapper"](lambda: unsafe(sys._getframe()))()


class _Finalized:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)  # raised in __del__: "unraisable"
        for _ in range(100):
            time.sleep(0.001)


def test_a_ctrl_c_in_a_finalizer_reaches_the_command(capsys):
    state: list = []
    with installed(), pytest.raises(KeyboardInterrupt):  # noqa: PT012 - a later bytecode
        obj = _Finalized()
        del obj  # its __del__ runs here, and the Ctrl-C raised in it is dropped there
        state.append("deleted")
        for _ in range(2000):
            time.sleep(0.001)
    assert state == ["deleted"]
    assert "Exception ignored" not in capsys.readouterr().err


def test_a_late_deferred_ctrl_c_does_not_outlive_the_command():
    # a Ctrl-C deferred as the command ends is dropped: the work is done
    done: list = []
    with installed():
        _compile(done)
    for _ in range(200):
        time.sleep(0.001)
    assert done == [True]


_PROBE = """
import os, signal, sys
import llvmlite.binding.executionengine as ee

set_cache = ee.ExecutionEngine.set_object_cache
sent = []


def set_object_cache(self, notify_func=None, getbuffer_func=None):
    def notify(module, buf):  # called back by LLVM as it hands over compiled code
        if not sent:
            sent.append(1)
            os.kill(os.getpid(), signal.SIGINT)
        return notify_func(module, buf)

    return set_cache(self, notify if notify_func else None, getbuffer_func)


ee.ExecutionEngine.set_object_cache = set_object_cache
from fomas.cli import entry

sys.exit(entry())
"""


def test_a_ctrl_c_in_llvms_callback_ends_the_command_cleanly(tmp_path):
    # a fresh numba cache: the run compiles, and the Ctrl-C comes from inside LLVM
    out = tmp_path / "o"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    args = ["run", "platoon", "--out", str(out), "--quiet", "--set", "simulation.t_end=0.04"]
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=tmp_path,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln and not ln.startswith("warning:")]
    assert r.returncode == 130, r.stderr
    assert lines == [f"fomas: interrupted; nothing was written and {out} is as it was"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]
    # numba's cache is whole: the same command, uninterrupted, runs from it
    r = subprocess.run(
        [sys.executable, "-m", "fomas.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert (out / "results.nc").is_file()

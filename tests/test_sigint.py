"""Ctrl-C lands only where Python code can take it (:mod:`fomas._sigint`).

A ``KeyboardInterrupt`` raised in a callback LLVM makes into numba through ctypes is
dropped there and leaves the compile half done: the command then goes on as if no
Ctrl-C had come, fails with numba's error ("no compiled object yet"), or dies of a
segmentation fault. One raised in a finalizer is printed and dropped. The command's
handler defers both until the code can take them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

import fomas._sigint
from fomas._sigint import installed, unsafe


@pytest.fixture(autouse=True)
def _python_handler():
    """Python's own SIGINT handler, whatever this process inherited (a shell's
    background job ignores SIGINT: no handler would run at all)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _default_sigint() -> None:  # for a child process: SIGINT as a terminal's
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# llvmlite's wrapper of LLVM's functions, and a callback from LLVM through it
_FFI_SRC = """
class Wrapper:
    def __init__(self, cfn):
        self._cfn = cfn

    def __call__(self, *args):
        return self._cfn(*args)

    def __enter__(self):  # llvmlite's lock calls numba's hook here
        return self._cfn()

    def __exit__(self, *exc):
        return None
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
        for _ in range(2000):
            time.sleep(0.001)
    assert done == [True]  # the callback ran to its end: the interrupt came after it
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_unsafe_reads_the_frames_modules():
    assert _FFI["Wrapper"](lambda: unsafe(sys._getframe()))()  # called back
    assert _FFI["Wrapper"](lambda: (lambda: unsafe(sys._getframe()))())()  # below one
    with _FFI["Wrapper"](lambda: unsafe(sys._getframe())) as inside:  # the lock's hook
        assert inside
    assert not unsafe(sys._getframe())
    other = {"__name__": "numba.core.stand_in"}  # numba's own code unwinds as usual
    exec(textwrap.dedent(_FFI_SRC), other)
    assert not other["Wrapper"](lambda: unsafe(sys._getframe()))()


def test_a_ctrl_c_waits_for_an_import_to_end(tmp_path, monkeypatch):
    """Inside an import (a C extension's initialization would turn the KeyboardInterrupt
    into ``ImportError: initialization failed``), the signal is deferred."""
    (tmp_path / "fomas_probe_import.py").write_text(
        "import sys\nfrom fomas._sigint import unsafe\nINSIDE = unsafe(sys._getframe())\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "fomas_probe_import", raising=False)
    import fomas_probe_import

    assert fomas_probe_import.INSIDE
    assert not unsafe(sys._getframe())  # once imported, the command's code is not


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
        t = time.monotonic()
        time.sleep(5.0)  # a blocking wait: the delivery, a signal, ends it
    assert state == ["deleted"]
    assert time.monotonic() - t < 4.0
    assert "Exception ignored" not in capsys.readouterr().err


def test_a_late_deferred_ctrl_c_does_not_outlive_the_command(monkeypatch):
    # a Ctrl-C still deferred as the command ends is dropped: the work is done
    monkeypatch.setattr(fomas._sigint, "RETRY_S", 0.5)  # no delivery before the end
    done: list = []
    t = time.monotonic()
    with installed():
        _compile(done)
    assert time.monotonic() - t < 0.45  # the end does not wait for the next delivery
    for _ in range(700):
        time.sleep(0.001)
    assert done == [True]


def test_installed_in_another_thread_changes_nothing():
    import threading

    hooks = []
    th = threading.Thread(target=lambda: _enter(hooks))
    th.start()
    th.join()
    assert hooks == [sys.unraisablehook, sys.unraisablehook]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _enter(hooks: list) -> None:
    hooks.append(sys.unraisablehook)
    with installed():
        hooks.append(sys.unraisablehook)


_SWEEP = """
import os, signal, sys, time
from fomas._sigint import installed
from fomas.sweep.interrupts import Interrupted, Interrupts


class Finalized:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)


with installed():
    try:
        with Interrupts(lambda: "kept") as intr:
            obj = Finalized()
            del obj  # the sweep's handler raises in __del__: dropped there, then again
            for _ in range(2000):
                time.sleep(0.001)
    except Interrupted as exc:
        print("interrupted:", exc)
"""


def test_a_ctrl_c_in_a_finalizer_is_one_ctrl_c_for_the_sweep():
    # the sweep's handler counts it once: an orderly stop, not the forced exit it
    # takes for a second Ctrl-C
    r = subprocess.run(
        [sys.executable, "-c", _SWEEP],
        capture_output=True, text=True, timeout=60, preexec_fn=_default_sigint,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout == "interrupted: kept\n"
    assert "Exception ignored" not in r.stderr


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
        preexec_fn=_default_sigint,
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

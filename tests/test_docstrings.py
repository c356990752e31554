"""Every public definition is documented in the numpydoc format the API reference renders.

Public is what :mod:`fomas._public` lists (what the API reference documents). The
checks (numpydoc's validation codes):

- ``GL08``: a docstring;
- ``PR01``/``PR02``/``PR10``: every parameter documented, none invented, well formatted;
- ``RT01``: a Returns section where a function returns a value;
- ``EX01``: an Examples section on every module-level function and class (their doctests
  run in the suite through ``--doctest-modules``).

Run as a script to list what fails, optionally for a module prefix::

    python tests/test_docstrings.py fomas.fractional
"""

from __future__ import annotations

import sys

import pytest

from fomas._public import public_modules
from fomas._public import public_objects as module_objects

numpydoc_validate = pytest.importorskip("numpydoc.validate")

ALL_CODES = ("GL08", "PR01", "PR02", "PR10", "RT01")
TOP_CODES = ("EX01",)


def public_objects(prefix: str = "fomas") -> list[tuple[str, bool]]:
    """``(qualified name, is module level)`` of every public function, class and method."""
    out: list[tuple[str, bool]] = []
    for name in public_modules():
        if not (name == prefix or name.startswith(prefix + ".")):
            continue
        for attr, _, members in module_objects(name):
            out.append((f"{name}.{attr}", True))
            out.extend((f"{name}.{attr}.{m}", False) for m in members)
    return out


def failures(prefix: str = "fomas") -> list[str]:
    """One line per failed check: ``qualified name: CODE message``."""
    lines = []
    for qualname, top in public_objects(prefix):
        codes = ALL_CODES + (TOP_CODES if top else ())
        result = numpydoc_validate.validate(qualname)
        for code, message in result["errors"]:
            if code in codes:
                lines.append(f"{qualname}: {code} {message}")
    return lines


def test_public_api_is_documented():
    bad = failures()
    assert not bad, f"{len(bad)} docstring checks fail:\n" + "\n".join(bad)


def test_the_public_set_is_not_empty():
    objs = public_objects()
    assert len([o for o in objs if o[1]]) > 150
    assert ("fomas.fractional.stepper.solve", True) in objs


if __name__ == "__main__":
    prefix = sys.argv[1] if len(sys.argv) > 1 else "fomas"
    bad = failures(prefix)
    print("\n".join(bad))
    print(f"{len(bad)} failing checks under {prefix}", file=sys.stderr)

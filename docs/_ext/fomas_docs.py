"""fomas's own Sphinx extension: the API pages and the scenario reference, from the code.

- At ``builder-inited`` it writes ``api/index.rst`` and one ``api/MODULE.rst`` per public
  module (:func:`fomas._public.public_modules`), each listing that module's public
  functions and classes (:func:`fomas._public.public_objects`), so a new public name is
  documented without editing the docs and a removed one disappears.
- The ``fomas-scenario-reference`` directive renders
  :func:`fomas.scenario.reference.reference_rst`: every scenario key with its type,
  allowed values, default, unit and meaning, from the schema and the parts' docstrings.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

_GROUPS = [
    (
        "Running scenarios",
        (
            "fomas.scenario",
            "fomas.sim",
            "fomas.swarm",
            "fomas.results",
            "fomas.seeds",
            "fomas.footprint",
            "fomas.report",
            "fomas.progress",
            "fomas.cli",
            "fomas.files",
            "fomas.errors",
        ),
    ),
    (
        "Agents, networks and control",
        (
            "fomas.agents",
            "fomas.network",
            "fomas.control",
            "fomas.parts",
            "fomas.registry",
            "fomas.compose",
        ),
    ),
    ("Fractional solver core", ("fomas.fractional", "fomas.testing")),
    (
        "Analysis, the paper and the bound",
        ("fomas.analysis", "fomas.paper", "fomas.bound", "fomas.floor"),
    ),
    ("Sweeps", ("fomas.sweep",)),
]


def _group(module: str) -> str:
    for title, prefixes in _GROUPS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return title
    return "Package"


def write_api(app) -> None:
    from fomas._public import public_modules, public_objects

    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    wanted = set()
    by_group: dict[str, list[str]] = {}
    for module in public_modules():
        mod = importlib.import_module(module)
        objs = public_objects(module)
        lines = [f"``{module}``", "=" * (len(module) + 4), ""]
        lines += [f".. automodule:: {module}", "   :no-members:", ""]
        for name, obj, _members in objs:
            full = f"{module}.{name}"
            if isinstance(obj, type):
                lines += [f".. autoclass:: {full}", "   :members:", "   :show-inheritance:"]
                if dataclasses.is_dataclass(obj):
                    # the fields are the class's Parameters; listed again they would be empty
                    names = ", ".join(f.name for f in dataclasses.fields(obj))
                    if names:
                        lines.append(f"   :exclude-members: {names}")
                lines.append("")
            else:
                lines += [f".. autofunction:: {full}", ""]
        if not objs and not (mod.__doc__ or "").strip():
            continue
        text = "\n".join(lines) + "\n"
        path = out / f"{module}.rst"
        wanted.add(path.name)
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")  # unchanged pages keep their mtime
        by_group.setdefault(_group(module), []).append(module)
    index = [
        "API reference",
        "=============",
        "",
        "Every public module, function and class, generated from the code's docstrings",
        "(numpydoc). Shapes are given in terms of followers ``N``, leaders ``M``, states",
        "``n``, inputs ``m``, saved times and realizations ``R``; times are in seconds.",
        "",
    ]
    for title, _ in [*_GROUPS, ("Package", ())]:
        mods = by_group.get(title)
        if not mods:
            continue
        index += [title, "-" * len(title), "", ".. toctree::", "   :maxdepth: 1", ""]
        index += [f"   {m}" for m in mods] + [""]
    text = "\n".join(index) + "\n"
    ipath = out / "index.rst"
    if not ipath.exists() or ipath.read_text(encoding="utf-8") != text:
        ipath.write_text(text, encoding="utf-8")
    for stale in out.glob("*.rst"):
        if stale.name != "index.rst" and stale.name not in wanted:
            stale.unlink()


class ScenarioReference(SphinxDirective):
    """``.. fomas-scenario-reference::``: every scenario key, generated from the schema."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from fomas.scenario.reference import reference_rst

        container = nodes.section()
        container.document = self.state.document
        text = StringList(reference_rst().splitlines(), source="fomas.scenario.reference")
        self.state.nested_parse(text, 0, container, match_titles=True)
        return container.children


def setup(app):
    app.connect("builder-inited", write_api)
    app.add_directive("fomas-scenario-reference", ScenarioReference)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}

"""Scenario files: validated TOML that builds a :class:`fomas.sim.Swarm` (SPEC §6, §8).

Every table and key is known: an unknown key is refused with the closest valid name;
every value is checked with the file, the key path, the value and what is allowed in
the message. ``--set key.path=value`` overrides go through the same checks.
Distributions are written ``{ uniform = [low, high] }`` or ``{ normal = [mean, std] }``
and drawn per realization from the scenario's seed.
"""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from fomas.agents import (
    ActuatorFault,
    Constant,
    Leaders,
    LinearAgents,
    Normal,
    Saturation,
    Sinusoid,
    Step,
    Uniform,
)
from fomas.control import (
    Eq4Trigger,
    IdealReference,
    LinearProtocol,
    Periodic,
    PlainLaw,
    ReferenceEstimator,
    SaturatedLinearLaw,
    SlidingModeLaw,
    Theorem3Trigger,
)
from fomas.errors import ConfigError, InputError
from fomas.fractional import ConstantDelay
from fomas.network import Topology
from fomas.sim import Disturbance, Swarm

__all__ = ["Scenario", "load", "shipped", "shipped_path"]

NUM, INT, STR, BOOL, MAT, DIST, LIST = (
    "number",
    "integer",
    "string",
    "boolean",
    "matrix",
    "dist",
    "list",
)

SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {"name": STR, "description": STR},
    "simulation": {
        "q": NUM,
        "t_end": NUM,
        "h": NUM,
        "seed": INT,
        "method": ("pece", "rect", "gl", "trap"),
        "save_every": INT,
        "realizations": INT,
        "history": ("auto", "direct", "soe"),
    },
    "network": {
        "followers": INT,
        "leaders": INT,
        "kind": ("random", "ring", "chain", "edges"),
        "p": NUM,
        "edges": LIST,
    },
    "agents": {"A": MAT, "B": MAT, "position_index": LIST, "x0": DIST},
    "leaders": {"A": MAT, "x0": DIST},
    "controller": {
        "law": ("plain", "smc", "saturated-linear", "protocol"),
        "K": MAT,
        "C": MAT,
        "eta": NUM,
        "adaptive": BOOL,
        "gamma_rho": NUM,
        "gamma_f": NUM,
        "gamma_d": NUM,
        "rho_min": NUM,
        "rho_hat0": NUM,
        "anti_windup": BOOL,
        "H": NUM,
        "boundary_layer": NUM,
    },
    "reference": {
        "kind": ("estimator", "ideal"),
        "kappa": NUM,
        "boundary_layer": NUM,
        "drift": BOOL,
    },
    "trigger": {
        "kind": ("eq4", "theorem3", "periodic"),
        "delta": NUM,
        "mu": NUM,
        "period": NUM,
        "dwell": NUM,
    },
    "fault": {"rho": DIST, "bias": DIST, "rho_onset": NUM, "bias_onset": NUM},
    "saturation": {"limit": NUM, "u_min": NUM, "u_max": NUM},
    "delay": {"tau": NUM},
    "disturbance": {
        "kind": ("none", "constant", "sinusoid", "step"),
        "amplitude": NUM,
        "omega": NUM,
        "value": NUM,
        "t0": NUM,
        "channel": ("state", "input"),
    },
    "noise": {"sigma": NUM},
}

DEFAULTS = {
    "simulation": {"method": "pece", "save_every": 1, "realizations": 1, "history": "auto"},
    "network": {"kind": "random", "p": 0.2},
    "agents": {"position_index": [0], "x0": 0.0},
    "leaders": {"x0": 0.0},
    "controller": {"law": "plain"},
    "reference": {"kind": "ideal"},
    "trigger": {"kind": "periodic"},
    "fault": {},
    "saturation": {},
    "delay": {},
    "disturbance": {"kind": "none", "channel": "state"},
    "noise": {"sigma": 0.0},
}
REQUIRED = {
    "simulation": ("q", "t_end", "h", "seed"),
    "network": ("followers", "leaders"),
    "agents": ("A", "B"),
    "leaders": ("A",),
}


def shipped() -> list[str]:
    """Names of the scenarios shipped with fomas."""
    files = resources.files("fomas.scenario").joinpath("files")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def shipped_path(name: str) -> Path:
    return Path(str(resources.files("fomas.scenario").joinpath("files", f"{name}.toml")))


def _suggest(key: str, valid) -> str:
    close = difflib.get_close_matches(key, list(valid), n=1)
    return f"; did you mean `{close[0]}`?" if close else ""


class Scenario:
    """A validated scenario: its source text, its settings (``data``) and :meth:`swarm`."""

    def __init__(self, data: dict, source: str, text: str, overrides: tuple[str, ...] = ()):
        self.source, self.text = source, text
        self.overrides = list(overrides)
        self._raw = data
        self.data = self._validate(data)

    @property
    def name(self) -> str:
        return self.data["scenario"].get("name", Path(self.source).stem)

    def err(self, path: str, value: Any, why: str) -> ConfigError:
        return ConfigError(f"{self.source}: `{path}` = {value!r}: {why}")

    def _validate(self, data: dict) -> dict:
        for table, body in data.items():
            if table not in SCHEMA:
                raise ConfigError(
                    f"{self.source}: unknown table `[{table}]`{_suggest(table, SCHEMA)}"
                    f" (tables: {', '.join(SCHEMA)})"
                )
            if not isinstance(body, dict):
                raise self.err(table, body, "must be a table")
            for key, value in body.items():
                if key not in SCHEMA[table]:
                    raise ConfigError(
                        f"{self.source}: unknown key `{table}.{key}`{_suggest(key, SCHEMA[table])}"
                        f" (keys of [{table}]: {', '.join(SCHEMA[table])})"
                    )
                self._check(f"{table}.{key}", SCHEMA[table][key], value)
        out = {t: {**DEFAULTS.get(t, {}), **data.get(t, {})} for t in SCHEMA}
        for table, keys in REQUIRED.items():
            for k in keys:
                if k not in out[table]:
                    raise ConfigError(f"{self.source}: missing key `{table}.{k}`")
        return out

    def _check(self, path: str, kind: Any, value: Any) -> None:
        if isinstance(kind, tuple):
            if value not in kind:
                raise self.err(path, value, f"must be one of {', '.join(map(repr, kind))}")
        elif kind == NUM:
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise self.err(path, value, "must be a finite number")
        elif kind == INT:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.err(path, value, "must be an integer")
        elif kind == STR:
            if not isinstance(value, str):
                raise self.err(path, value, "must be a string")
        elif kind == BOOL:
            if not isinstance(value, bool):
                raise self.err(path, value, "must be true or false")
        elif kind in (MAT, LIST):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise self.err(
                    path, value, "must be a number or a (nested) list of numbers"
                ) from None
            if not np.isfinite(arr).all():
                raise self.err(path, value, "must be finite")
        elif kind == DIST:
            if isinstance(value, dict):
                if len(value) != 1 or next(iter(value)) not in ("uniform", "normal"):
                    raise self.err(
                        path,
                        value,
                        "a distribution is { uniform = [low, high] } or { normal = [mean, std] }",
                    )
                ((k, v),) = value.items()
                if not (isinstance(v, list) and len(v) == 2):
                    raise self.err(path, value, f"`{k}` takes two numbers")
                self._check(path, LIST, v)
            else:
                self._check(path, MAT, value)

    def with_overrides(self, sets: list[str]) -> Scenario:
        """A copy with ``key.path=value`` overrides (values in TOML syntax)."""
        data = copy.deepcopy(self._raw)
        for item in sets:
            if "=" not in item:
                raise ConfigError(f"--set {item!r}: expected key.path=value")
            key, val = item.split("=", 1)
            parts = key.strip().split(".")
            if len(parts) != 2:
                raise ConfigError(f"--set {item!r}: keys are table.key, e.g. simulation.q")
            try:
                v = tomllib.loads(f"v = {val.strip()}")["v"]
            except tomllib.TOMLDecodeError:
                v = val.strip()
            data.setdefault(parts[0], {})[parts[1]] = v
        return Scenario(data, self.source + " (with --set)", self.text, (*self.overrides, *sets))

    # -- building -------------------------------------------------------------------
    def _dist(self, path, v):
        if isinstance(v, dict):
            ((k, (a, b)),) = v.items()
            return Uniform(a, b) if k == "uniform" else Normal(a, b)
        return np.asarray(v, dtype=float)

    def swarm(self) -> Swarm:
        """Build the :class:`~fomas.sim.Swarm` (all parts validated)."""
        d = self.data
        try:
            return self._swarm(d)
        except ConfigError:
            raise
        except InputError as exc:
            raise ConfigError(f"{self.source}: {exc}") from None

    def _swarm(self, d) -> Swarm:
        sim, net = d["simulation"], d["network"]
        N, M = net["followers"], net["leaders"]
        rng = np.random.default_rng(np.random.SeedSequence(sim["seed"], spawn_key=(2**31,)))
        kind = net["kind"]
        if kind == "random":
            top = Topology.random(N, M, net["p"], rng)
        elif kind == "ring":
            top = Topology.ring(N, M)
        elif kind == "chain":
            top = Topology.chain(N, M)
        else:
            top = Topology.from_edges(N, M, [tuple(e) for e in net.get("edges", [])])
        ag = LinearAgents(
            d["agents"]["A"], d["agents"]["B"], tuple(int(i) for i in d["agents"]["position_index"])
        )
        ld = Leaders(d["leaders"]["A"])
        c = d["controller"]
        law = c["law"]
        kw = {k: v for k, v in c.items() if k != "law"}
        if law == "plain":
            ctrl = PlainLaw(**{k: kw[k] for k in ("K", "C") if k in kw})
        elif law == "smc":
            ctrl = SlidingModeLaw(**kw)
        elif law == "saturated-linear":
            sat = d["saturation"]
            lim = sat.get("limit")
            ctrl = SaturatedLinearLaw(
                K=kw.get("K", [[1.0] * ag.n]),
                u_min=sat.get("u_min", -lim if lim is not None else -1.0),
                u_max=sat.get("u_max", lim if lim is not None else 1.0),
            )
        else:
            ctrl = LinearProtocol(K=kw.get("K", [[1.0] * ag.n]))
        r = d["reference"]
        ref = (
            ReferenceEstimator(
                r.get("kappa", 1.0), r.get("boundary_layer", 0.0), r.get("drift", False)
            )
            if r["kind"] == "estimator"
            else IdealReference()
        )
        t = d["trigger"]
        dw = t.get("dwell", 0.0)
        trig = {
            "eq4": lambda: Eq4Trigger(t.get("delta", 0.02), dw),
            "theorem3": lambda: Theorem3Trigger(t.get("mu", 0.05), t.get("delta", 1e-4), dw),
            "periodic": lambda: Periodic(t.get("period", 0.0), dw),
        }[t["kind"]]()
        f = d["fault"]
        fault = ActuatorFault(
            rho=self._dist("fault.rho", f.get("rho", 1.0)),
            rho_onset=f.get("rho_onset", 0.0),
            bias=self._dist("fault.bias", f.get("bias", 0.0)),
            bias_onset=f.get("bias_onset", 0.0),
        )
        s = d["saturation"]
        if "limit" in s:
            satur = Saturation.symmetric(s["limit"])
        else:
            satur = Saturation(s.get("u_min", -np.inf), s.get("u_max", np.inf))
        delay = ConstantDelay(d["delay"]["tau"]) if "tau" in d["delay"] else None
        ds = d["disturbance"]
        dist = None
        if ds["kind"] == "sinusoid":
            dist = Disturbance(
                Sinusoid(ds.get("amplitude", 0.0), ds.get("omega", 1.0)), ds["channel"]
            )
        elif ds["kind"] == "constant":
            dist = Disturbance(Constant(ds.get("value", 0.0)), ds["channel"])
        elif ds["kind"] == "step":
            dist = Disturbance(Step(ds.get("value", 0.0), ds.get("t0", 0.0)), ds["channel"])
        sw = Swarm(
            agents=ag,
            leaders=ld,
            topology=top,
            controller=ctrl,
            q=sim["q"],
            reference=ref,
            trigger=trig,
            fault=fault,
            saturation=satur,
            delay=delay,
            disturbance=dist,
            sigma=d["noise"]["sigma"],
            x0=self._dist("agents.x0", d["agents"]["x0"]),
            x0_leaders=self._dist("leaders.x0", d["leaders"]["x0"]),
        )
        return sw


def load(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name, or a TOML file by path."""
    p = Path(name_or_path)
    if not p.suffix and not p.exists():
        if name_or_path not in shipped():
            raise ConfigError(
                f"no scenario named {name_or_path!r}{_suggest(name_or_path, shipped())}; shipped: "
                f"{', '.join(shipped())} (or give a path to a .toml file)"
            )
        p = shipped_path(name_or_path)
    if not p.exists():
        raise ConfigError(f"{name_or_path}: no such file")
    text = p.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return Scenario(data, str(p) if p.parent != shipped_path("x").parent else p.name, text)

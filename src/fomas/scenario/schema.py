"""Scenario files: validated TOML that builds a :class:`fomas.sim.Swarm` (SPEC §6, §8).

Every table and key is known (:data:`SCHEMA`): an unknown key is refused with the
closest valid name; every value is checked with the file, the key path, the value and
what is allowed in the message. ``--set key.path=value`` overrides go through the same
checks; key paths are dotted as in the file, with an index into arrays of tables
(``gps_spoofing.0.onset``). Value forms:

- distributions ``{ uniform = [low, high] }`` or ``{ normal = [mean, std] }`` (``low``
  and ``high`` may be one value per state), drawn per realization from the seed;
- signals ``{ kind = "constant" | "sinusoid" | "step" | "sum", ... }`` (keys in
  :data:`SIGNAL_KEYS`; a sum has ``terms = [signal, ...]``), for ``leaders.reference``,
  ``fault.bias_signal`` and the ``[disturbance]`` table itself;
- arrays of tables ``[[gps_spoofing]]`` and ``[[links.false_data]]``, one per attack.

Tables: ``[scenario]`` (name, description, kind: ``"platoon"`` adds the spacing
figure), ``[simulation]`` (q, t_end, h, seed, method, history, save_every,
divergence_limit), ``[network]`` (random, ring, chain, k-nearest or explicit edges;
explicit weights ``alpha``), ``[agents]`` (``model = "linear"`` with A, B, or
``"double-integrator"``, ``"vehicle"``), ``[leaders]``, ``[controller]``,
``[reference]``, ``[trigger]``, ``[fault]``, ``[saturation]``, ``[delay]`` (constant
``tau`` or ``kind = "sinusoid"``), ``[disturbance]``, ``[noise]`` (Brownian ``sigma``,
``sensor_std``), ``[[gps_spoofing]]``, ``[links]`` (packet_loss, delay, false data) and
``[compare]`` (the sliding-mode surface and gains of ``fomas compare``, see
:mod:`fomas.paper.baselines`). Random graphs (and the positions k-nearest uses)
are drawn from ``SeedSequence(seed, spawn_key=(2**31,))``, apart from the realizations'
streams.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from fomas import registry
from fomas.agents import (
    ActuatorFault,
    Constant,
    GPSSpoofing,
    Leaders,
    LinearAgents,
    Normal,
    Saturation,
    SensorNoise,
    Signal,
    Sinusoid,
    Step,
    Sum,
    Uniform,
)
from fomas.agents.signals import draw
from fomas.errors import ConfigError, InputError
from fomas.fractional import ConstantDelay, VaryingDelay
from fomas.network import FalseData, LinkModel, Topology
from fomas.sim import Disturbance, Swarm

__all__ = ["Scenario", "load", "shipped", "shipped_path"]

NUM, INT, STR, BOOL, MAT, DIST, LIST, SIGNAL, TERMS, EDGES = (
    "number",
    "integer",
    "string",
    "boolean",
    "matrix",
    "dist",
    "list",
    "signal",
    "signals",
    "edges",
)

# A signal is an inline table { kind = "...", ... }; the keys each kind takes:
SIGNAL_KEYS: dict[str, dict[str, Any]] = {
    "constant": {"value": MAT},
    "sinusoid": {"amplitude": MAT, "omega": NUM, "phase": MAT, "offset": MAT},
    "step": {"value": MAT, "t0": NUM},
    "sum": {"terms": TERMS},
}

SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {
        "name": STR,
        "description": STR,
        "kind": ("generic", "uav", "surveillance", "platoon"),
    },
    "simulation": {
        "q": NUM,
        "t_end": NUM,
        "h": NUM,
        "seed": INT,
        "method": ("pece", "rect", "gl", "trap"),
        "save_every": INT,
        "history": ("auto", "direct", "soe"),
        "start": ("auto", "lubich", "none"),
        "history_tol": NUM,
        "divergence_limit": NUM,
    },
    "network": {
        "followers": INT,
        "leaders": INT,
        "kind": ("random", "ring", "chain", "k-nearest", "edges"),
        "p": NUM,
        "p_leader": NUM,
        "k": INT,
        "weight": NUM,
        "edges": EDGES,
        "alpha": MAT,
    },
    # agents, controller, reference, trigger: derived from the registry (below)
    "leaders": {"A": MAT, "B": MAT, "reference": SIGNAL, "x0": DIST},
    "fault": {
        "rho": DIST,
        "bias": DIST,
        "rho_onset": NUM,
        "bias_onset": NUM,
        "bias_signal": SIGNAL,
        "Delta": MAT,
        "Delta_onset": NUM,
    },
    "saturation": {"limit": MAT, "u_min": MAT, "u_max": MAT},
    "delay": {
        "kind": ("constant", "sinusoid"),
        "tau": MAT,
        "mean": MAT,
        "amplitude": MAT,
        "omega": NUM,
    },
    "disturbance": {
        "kind": ("none", *SIGNAL_KEYS),
        **{k: v for keys in SIGNAL_KEYS.values() for k, v in keys.items()},
        "channel": ("state", "input"),
    },
    "noise": {"sigma": MAT, "sensor_std": MAT},
    "gps_spoofing": [{"agents": LIST, "bias": MAT, "drift": MAT, "onset": NUM}],
    "links": {
        "packet_loss": MAT,
        "delay": MAT,
        "false_data": [{"links": LIST, "value": MAT, "onset": NUM}],
    },
    "compare": {
        "C": MAT,
        "K": MAT,
        "eta": NUM,
        "gamma_rho": NUM,
        "gamma_f": NUM,
        "gamma_d": NUM,
        "rho_min": NUM,
        "H": NUM,
        "boundary_layer": NUM,
    },
}

DEFAULTS: dict[str, Any] = {
    "scenario": {"kind": "generic"},
    "simulation": {
        "method": "pece",
        "save_every": 1,
        "history": "auto",
        "start": "auto",
        "history_tol": 1e-12,
        "divergence_limit": 1e6,
    },
    "network": {"kind": "random", "p": 0.2, "weight": 1.0},
    "agents": {"model": "linear", "x0": 0.0},
    "leaders": {"x0": 0.0},
    "controller": {"law": "plain"},
    "reference": {"kind": "ideal"},
    "trigger": {"kind": "periodic"},
    "fault": {},
    "saturation": {},
    "delay": {"kind": "constant"},
    "disturbance": {"kind": "none", "channel": "state"},
    "noise": {"sigma": 0.0},
    "gps_spoofing": [],
    "links": {},
    "compare": {},
}
_NET = ("followers", "leaders", "kind", "alpha")
_SIG = {k: ("kind", "channel", *keys) for k, keys in SIGNAL_KEYS.items()}
#: Keys each kind of a table takes (``table: (selector, {kind: keys})``): a key the
#: chosen kind would ignore is refused rather than silently dropped.
KIND_KEYS: dict[str, tuple[str, dict[str, tuple[str, ...]]]] = {
    "network": (
        "kind",
        {
            "random": (*_NET, "p", "p_leader", "weight"),
            "ring": (*_NET, "weight"),
            "chain": (*_NET, "weight"),
            "k-nearest": (*_NET, "k", "weight"),
            "edges": (*_NET, "edges"),
        },
    ),
    "delay": (
        "kind",
        {"constant": ("kind", "tau"), "sinusoid": ("kind", "mean", "amplitude", "omega")},
    ),
    "disturbance": ("kind", {"none": ("kind", "channel"), **_SIG}),
}

#: The tables of the parts a scenario selects by name, from :mod:`fomas.registry`:
#: ``table: (registry kind, selector key, keys every kind of the table takes)``.
PART_TABLES = {
    "agents": ("model", "model", {"x0": DIST}),
    "controller": ("law", "law", {}),
    "reference": ("reference", "kind", {}),
    "trigger": ("trigger", "kind", {}),
}
#: Each part's own keys and type tags: ``table: {name: {key: tag}}``.
KIND_TAGS: dict[str, dict[str, dict[str, Any]]] = {}


def _derive() -> None:
    """SCHEMA, KIND_KEYS and KIND_TAGS of the part tables, from the registry (built-in
    parts and plug-ins alike)."""
    for table, (kind, selector, extra) in PART_TABLES.items():
        names = registry.names(kind)
        union: dict[str, Any] = {selector: tuple(names)}
        own: dict[str, tuple[str, ...]] = {}
        KIND_TAGS[table] = {}
        for name in names:
            tags = {**registry.keys(kind, name), **extra}
            KIND_TAGS[table][name] = tags
            own[name] = (selector, *tags)
            for key, tag in tags.items():
                union[key] = tag if union.get(key, tag) == tag else MAT  # most permissive
        SCHEMA[table] = union
        KIND_KEYS[table] = (selector, own)


_derive()

#: The largest seed: SeedSequence takes any integer >= 0, and every file keeps it whole.
MAX_SEED = 2**63 - 1
#: A scenario name names a directory: a safe slug, never a path.
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,99}")

REQUIRED = {
    "simulation": ("q", "t_end", "h", "seed"),
    "network": ("followers", "leaders"),
}


def shipped() -> list[str]:
    """Names of the scenarios shipped with fomas.

    Returns
    -------
    list of str
        The names, sorted; each one loads with :func:`load`.

    Examples
    --------
    >>> from fomas.scenario import shipped
    >>> shipped()
    ['example1', 'example2', 'large', 'platoon', 'surveillance-2d', 'surveillance-3d']
    """
    files = resources.files("fomas.scenario").joinpath("files")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def shipped_path(name: str) -> Path:
    """The path of the shipped scenario file ``name``.

    Parameters
    ----------
    name : str
        A name from :func:`shipped`.

    Returns
    -------
    pathlib.Path
        ``NAME.toml`` in the package's scenario directory; it is not checked to
        exist.

    Examples
    --------
    >>> from fomas.scenario import shipped_path
    >>> path = shipped_path("example2")
    >>> path.name, path.exists()
    ('example2.toml', True)
    """
    return Path(str(resources.files("fomas.scenario").joinpath("files", f"{name}.toml")))


def _suggest(key: str, valid) -> str:
    close = difflib.get_close_matches(key, list(valid), n=1)
    return f"; did you mean `{close[0]}`?" if close else ""


def _signal(spec: dict) -> Signal:
    kind = spec["kind"]
    kw = {k: v for k, v in spec.items() if k != "kind"}
    if kind == "constant":
        return Constant(**kw)
    if kind == "sinusoid":
        return Sinusoid(**kw)
    if kind == "step":
        return Step(**kw)
    return Sum(tuple(_signal(t) for t in kw.get("terms", [])))


class Scenario:
    """A validated scenario: its source text, its settings (``data``) and :meth:`swarm`.

    ``data`` holds every table of :data:`SCHEMA` with the defaults filled in. The
    constructor checks every table, key and value (see the module docstring); the parts
    themselves are built, and checked against each other, by :meth:`swarm`. Most
    scenarios come from :func:`load`; :meth:`with_overrides` derives a new one.

    Parameters
    ----------
    data : dict
        The scenario's tables as parsed from TOML (:func:`tomllib.loads`), without
        defaults.
    source : str
        Where it came from (a file's path, a shipped file's name), used in every
        error message.
    text : str
        The source text (written to the results' ``scenario`` attribute, so a dataset
        says what made it).
    overrides : tuple of str, optional
        The ``key.path=value`` overrides already applied to ``data`` (recorded in the
        results' ``overrides`` attribute).

    Attributes
    ----------
    data : dict
        Every table of ``SCHEMA``, validated, with the defaults filled in.
    source : str
        As given.
    text : str
        As given.
    overrides : list of str
        As given.

    Raises
    ------
    ConfigError
        For an unknown table or key (with the closest valid name), a missing required
        key, or a value of the wrong type or outside what is allowed.

    Examples
    --------
    >>> import tomllib
    >>> from fomas.scenario import Scenario
    >>> text = '''
    ... [simulation]
    ... q = 0.9
    ... t_end = 0.1
    ... h = 0.01
    ... seed = 1
    ...
    ... [network]
    ... followers = 2
    ... leaders = 1
    ... kind = "chain"
    ...
    ... [agents]
    ... A = [[0.0]]
    ... B = [1.0]
    ...
    ... [leaders]
    ... A = [[0.0]]
    ... x0 = 1.0
    ...
    ... [controller]
    ... K = 2.0
    ... C = [1.0]
    ... '''
    >>> sc = Scenario(tomllib.loads(text), "tiny.toml", text)
    >>> sc.name, sc.kind, sc.data["trigger"], sc.data["simulation"]["method"]
    ('tiny', 'generic', {'kind': 'periodic'}, 'pece')
    >>> sw = sc.swarm()
    >>> sw.N, sw.M
    (2, 1)
    >>> Scenario({**tomllib.loads(text), "simulation": {"q": 0.9}}, "bad.toml", text)
    Traceback (most recent call last):
        ...
    fomas.errors.ConfigError: bad.toml: missing key `simulation.t_end`
    """

    def __init__(self, data: dict, source: str, text: str, overrides: tuple[str, ...] = ()):
        self.source, self.text = source, text
        self.overrides = list(overrides)
        self._raw = data
        self.data = self._validate(data)

    @property
    def name(self) -> str:
        """The scenario's ``[scenario] name``, else a safe slug of its file's name."""
        name = self.data["scenario"].get("name")
        if name is None:
            stem = Path(self.source.removesuffix(" (with --set)")).stem
            name = re.sub(r"[^A-Za-z0-9._-]+", "-", stem).lstrip(".-")[:100] or "scenario"
        return name

    @property
    def kind(self) -> str:
        """The scenario's ``[scenario] kind``, ``"generic"`` by default.

        The others are ``"uav"``, ``"surveillance"`` and ``"platoon"`` (which adds the
        spacing figure).
        """
        return self.data["scenario"]["kind"]

    def err(self, path: str, value: Any, why: str) -> ConfigError:
        """The error for the value at ``path``: the source, the key path, the value, why.

        Parameters
        ----------
        path : str
            The dotted key path (``simulation.seed``, ``gps_spoofing.0.onset``).
        value : object
            The value given there.
        why : str
            What is allowed.

        Returns
        -------
        ConfigError
            The error, to be raised by the caller.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> print(load("example2").err("simulation.h", -1.0, "must be > 0"))
        example2.toml: `simulation.h` = -1.0: must be > 0
        """
        return ConfigError(f"{self.source}: `{path}` = {value!r}: {why}")

    # -- validation -----------------------------------------------------------------
    def _validate(self, data: dict) -> dict:
        for table in data:
            if table not in SCHEMA:
                raise ConfigError(
                    f"{self.source}: unknown table `[{table}]`{_suggest(table, SCHEMA)}"
                    f" (tables: {', '.join(SCHEMA)})"
                )
        self._check_body("", SCHEMA, data)
        out = {
            t: copy.deepcopy(data.get(t, []))
            if isinstance(SCHEMA[t], list)
            else {**DEFAULTS.get(t, {}), **copy.deepcopy(data.get(t, {}))}
            for t in SCHEMA
        }
        for table, keys in REQUIRED.items():
            for k in keys:
                if k not in out[table]:
                    raise ConfigError(f"{self.source}: missing key `{table}.{k}`")
        for table, (selector, kinds) in KIND_KEYS.items():
            kind = out[table][selector]
            for k, v in data.get(table, {}).items():
                if k not in kinds[kind]:
                    raise self.err(
                        f"{table}.{k}",
                        v,
                        f"{selector} = {kind!r} does not use it (its keys: "
                        f"{', '.join(kinds[kind])}); replace the whole table to switch kinds, "
                        f"e.g. --set '{table}={{ {selector} = ... }}'",
                    )
                if table in KIND_TAGS and k != selector:
                    self._check(f"{table}.{k}", KIND_TAGS[table][kind][k], v)
        for table, (kind, selector, _) in PART_TABLES.items():
            name = out[table][selector]
            for k, d in registry.defaults(kind, name).items():
                if d is registry.REQUIRED and k not in out[table]:
                    raise ConfigError(
                        f"{self.source}: missing key `{table}.{k}` "
                        f"(needed by {selector} = {name!r})"
                    )
        sat = data.get("saturation", {})
        if "limit" in sat and ("u_min" in sat or "u_max" in sat):
            raise self.err(
                "saturation.limit", sat["limit"], "give either `limit` or `u_min`/`u_max`, not both"
            )
        for key in ("followers", "leaders"):  # named as the file names them
            if out["network"][key] < 1:
                raise self.err(f"network.{key}", out["network"][key], "must be at least 1")
        sim = out["simulation"]
        if not 0 < sim["q"] <= 1:
            raise self.err("simulation.q", sim["q"], "must be in (0, 1] (the Caputo order)")
        if sim["save_every"] < 1:
            raise self.err("simulation.save_every", sim["save_every"], "must be at least 1")
        for key in ("sigma", "sensor_std"):
            v = out["noise"].get(key)
            if v is not None and np.any(np.asarray(v, dtype=float) < 0):
                raise self.err(f"noise.{key}", v, "must be >= 0 (a standard deviation)")
        if not 0 <= sim["seed"] <= MAX_SEED:
            raise self.err(
                "simulation.seed", sim["seed"], f"must be in [0, 2**63 - 1 = {MAX_SEED}]"
            )
        name = out["scenario"].get("name")
        if name is not None and not _NAME.fullmatch(name):
            raise self.err(
                "scenario.name",
                name,
                "must be a plain name of letters, digits, '.', '_' or '-' (at most 100, not "
                "starting with '.' or '-'): it names the output directory results/NAME",
            )
        self._check_steps(sim)
        for path, v in (
            ("agents.position_index", out["agents"].get("position_index", [])),
            *(
                (f"gps_spoofing.{i}.agents", g.get("agents", []))
                for i, g in enumerate(out["gps_spoofing"])
            ),
        ):
            if not isinstance(v, list) or not all(
                isinstance(x, int) and not isinstance(x, bool) for x in v
            ):
                raise self.err(path, v, "must be a list of integer indices")
        if out["agents"]["model"] == "linear" and "A" not in out["leaders"]:
            raise ConfigError(f"{self.source}: missing key `leaders.A`")
        return out

    def _check_steps(self, sim: dict) -> None:
        """The stepper's keys: a whole number of steps, a start the method takes, a history
        tolerance the kernel compression can reach."""
        if not 1e-15 <= sim["history_tol"] < 1e-2:
            raise self.err("simulation.history_tol", sim["history_tol"], "must be in [1e-15, 1e-2)")
        if sim["start"] == "lubich" and sim["method"] == "gl":
            raise self.err(
                "simulation.start", "lubich", "is for methods 'pece', 'rect' and 'trap', not 'gl'"
            )
        for key in ("h", "t_end"):  # named here, before a part is built and warns
            if not sim[key] > 0:
                raise self.err(f"simulation.{key}", sim[key], "must be > 0 s")
        ratio = sim["t_end"] / sim["h"]
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise self.err(
                "simulation.t_end",
                sim["t_end"],
                f"must be a whole number of steps h = {sim['h']:g} (t_end / h = {ratio:.6g})",
            )

    def _check_body(self, prefix: str, schema: dict, body: Any) -> None:
        where = prefix.rstrip(".")
        if not isinstance(body, dict):
            raise self.err(where, body, "must be a table")
        for key, value in body.items():
            path = f"{prefix}{key}"
            if key not in schema:
                table = f"[{where}]" if where else "the file"
                raise ConfigError(
                    f"{self.source}: unknown key `{path}`{_suggest(key, schema)}"
                    f" (keys of {table}: {', '.join(schema)})"
                )
            kind = schema[key]
            if isinstance(kind, dict):
                self._check_body(f"{path}.", kind, value)
            elif isinstance(kind, list):
                if not isinstance(value, list):
                    raise self.err(path, value, f"must be an array of tables ([[{path}]])")
                for i, item in enumerate(value):
                    self._check_body(f"{path}.{i}.", kind[0], item)
            else:
                self._check(path, kind, value)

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
        elif kind == SIGNAL:
            self._check_signal(path, value)
        elif kind == EDGES:
            if not isinstance(value, list):
                raise self.err(path, value, "must be a list of edges [src, dst] or [src, dst, w]")
            for i, e in enumerate(value):
                if (
                    not isinstance(e, list)
                    or len(e) not in (2, 3)
                    or not all(isinstance(x, int) and not isinstance(x, bool) for x in e[:2])
                ):
                    raise self.err(
                        f"{path}.{i}",
                        e,
                        "an edge is [src, dst] or [src, dst, weight], nodes as integers",
                    )
                if len(e) == 3:
                    self._check(f"{path}.{i}", NUM, e[2])
        elif kind == TERMS:
            if not isinstance(value, list):
                raise self.err(path, value, "must be a list of signals")
            for i, term in enumerate(value):
                self._check_signal(f"{path}.{i}", term)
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

    def _check_signal(self, path: str, value: Any) -> None:
        kinds = ", ".join(map(repr, SIGNAL_KEYS))
        if not isinstance(value, dict) or value.get("kind") not in SIGNAL_KEYS:
            raise self.err(
                path,
                value,
                f"a signal is an inline table {{ kind = ... }} with kind one of {kinds}",
            )
        keys = SIGNAL_KEYS[value["kind"]]
        for k, v in value.items():
            if k == "kind":
                continue
            if k not in keys:
                raise ConfigError(
                    f"{self.source}: unknown key `{path}.{k}` for a {value['kind']!r} signal"
                    f"{_suggest(k, keys)} (its keys: kind, {', '.join(keys)})"
                )
            self._check(f"{path}.{k}", keys[k], v)

    def with_overrides(self, sets: list[str]) -> Scenario:
        """A copy with ``key.path=value`` overrides (values in TOML syntax).

        Key paths are dotted as in the file: ``simulation.q``, ``links.packet_loss``,
        ``gps_spoofing.0.onset`` (an index into an array of tables),
        ``disturbance.terms.1.omega``. A value that is not valid TOML is taken as a
        string (``simulation.method=rect``); a table name alone replaces the whole
        table (``trigger={ kind = "periodic" }``). The overrides are applied to the
        file's data as read, in order, and the result is validated as a whole; this
        scenario is unchanged.

        Parameters
        ----------
        sets : list of str
            The ``key.path=value`` items (``--set``).

        Returns
        -------
        Scenario
            The new scenario; its ``source`` ends in ``" (with --set)"`` and its
            ``overrides`` add ``sets`` to this one's.

        Raises
        ------
        ConfigError
            For an item without ``=``, an unknown table or key, an index out of range,
            or a value the schema refuses.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> sc = load("platoon").with_overrides(["simulation.t_end=0.04", "simulation.method=rect"])
        >>> sc.source, sc.overrides
        ('platoon.toml (with --set)', ['simulation.t_end=0.04', 'simulation.method=rect'])
        >>> sc.data["simulation"]["t_end"], sc.data["simulation"]["method"]
        (0.04, 'rect')
        >>> sc.with_overrides(["simulation.tend=1"])
        Traceback (most recent call last):
            ...
        fomas.errors.ConfigError: platoon.toml (with --set): unknown key `simulation.tend`; ...
        """
        data = copy.deepcopy(self._raw)
        for item in sets:
            if "=" not in item:
                raise ConfigError(f"--set {item!r}: expected key.path=value")
            key, val = item.split("=", 1)
            parts = key.strip().split(".")
            if not all(parts):
                raise ConfigError(f"--set {item!r}: keys are table.key, e.g. simulation.q")
            try:
                v = tomllib.loads(f"v = {val.strip()}")["v"]
            except tomllib.TOMLDecodeError:
                v = val.strip()
            if parts[0] not in SCHEMA:
                raise ConfigError(
                    f"--set {item!r}: unknown table `[{parts[0]}]`{_suggest(parts[0], SCHEMA)}"
                    f" (tables: {', '.join(SCHEMA)})"
                )
            if len(parts) == 1:  # a whole table: --set 'trigger={ kind = "periodic" }'
                if not isinstance(v, dict | list):
                    raise ConfigError(
                        f"--set {item!r}: a whole table takes an inline table "
                        f"{{ key = value, ... }}; a single key is {parts[0]}.KEY=VALUE"
                    )
                data[parts[0]] = v
                continue
            cur: Any = data
            for i, part in enumerate(parts[:-1]):
                cur = self._descend(cur, part, parts[: i + 1], item, parts[i + 1])
            if not isinstance(cur, dict | list):
                raise ConfigError(
                    f"--set {item!r}: `{'.'.join(parts[:-1])}` is a value, not a table"
                )
            last = parts[-1]
            if isinstance(cur, list):
                idx = self._index(cur, last, parts, item)
                cur[idx] = v
            else:
                cur[last] = v
        source = (
            self.source if self.source.endswith(" (with --set)") else self.source + " (with --set)"
        )
        return Scenario(data, source, self.text, (*self.overrides, *sets))

    def _index(self, seq: list, part: str, parts, item) -> int:
        if not part.isdigit() or int(part) >= len(seq):
            where = f"`{'.'.join(parts[:-1])}`"
            have = f"indices 0..{len(seq) - 1}" if seq else "no entries (add them in the file)"
            raise ConfigError(f"--set {item!r}: {where} has {have}, got {part!r}")
        return int(part)

    def _descend(self, cur: Any, part: str, parts, item, nxt: str) -> Any:
        if isinstance(cur, list):
            return cur[self._index(cur, part, parts, item)]
        if not isinstance(cur, dict):
            raise ConfigError(f"--set {item!r}: `{'.'.join(parts[:-1])}` is a value, not a table")
        if part not in cur:
            cur[part] = [] if nxt.isdigit() else {}
        return cur[part]

    # -- building -------------------------------------------------------------------
    def _dist(self, v, path: str):
        if isinstance(v, dict):
            ((k, (a, b)),) = v.items()
            try:
                return Uniform(a, b) if k == "uniform" else Normal(a, b)
            except InputError as exc:  # named by the key that gave it
                raise self.err(path, v, str(exc)) from None
        return np.asarray(v, dtype=float)

    def agents(self) -> LinearAgents:
        """The followers' model (without building the rest).

        Returns
        -------
        fomas.agents.LinearAgents
            The model of ``[agents]`` (its ``model`` from the registry).

        Raises
        ------
        ConfigError
            When the ``[agents]`` table does not make a valid model.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> ag = load("platoon").agents()
        >>> ag.n, ag.m
        (3, 1)
        """
        return self._part("agents", lambda: self._agents(self.data["agents"]))

    def footprint(self, R: int = 1):
        """The estimated peak memory of a run of ``R`` realizations, from the sizes alone.

        No graph is built; see :mod:`fomas.footprint` for what is counted.

        Parameters
        ----------
        R : int, optional
            The number of realizations run together.

        Returns
        -------
        fomas.footprint.Footprint
            The estimate, in bytes, by part.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> sc = load("platoon")
        >>> sc.footprint(R=4).certain > sc.footprint().certain
        True
        """
        from fomas.footprint import estimate, steps
        from fomas.parts import Context

        d = self.data
        sim, net = d["simulation"], d["network"]
        ag = self.agents()
        N, M = net["followers"], net["leaders"]
        ctx = Context.sizes(N, M, ag.n, ag.m)
        law = self._part(
            "controller",
            lambda: self._controller(d["controller"], d["saturation"], ag.n, d["delay"]),
        )
        ref = self._part("reference", lambda: self._reference(d["reference"]))
        trig = d["trigger"]
        return estimate(
            N=N,
            M=M,
            n=ag.n,
            m=ag.m,
            n_steps=steps(sim["t_end"], sim["h"]),
            R=R,
            save_every=sim["save_every"],
            ref_states=sum(s.size for s in ref.states(ctx)),
            law_states=sum(s.size for s in law.states(ctx)),
            history=sim["history"],
            noisy=bool(np.any(np.asarray(d["noise"]["sigma"], dtype=float) > 0)),
            events_per_step=(
                N if trig["kind"] == "periodic" and trig.get("period", 0.0) == 0 else None
            ),
        )

    def check_memory(self, R: int = 1) -> None:
        """Refuse, before anything is built, a run too large for the memory available.

        The estimate (:meth:`footprint`) is checked by :func:`fomas.footprint.check`.

        Parameters
        ----------
        R : int, optional
            The number of realizations run together.

        Raises
        ------
        ConfigError
            When the estimate (:meth:`footprint`) exceeds the memory available; the
            message says how much is needed and what shrinks it.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> load("platoon").check_memory()
        >>> load("platoon").with_overrides(["network.followers=1000000"]).check_memory()
        Traceback (most recent call last):
            ...
        fomas.errors.ConfigError: platoon.toml (with --set): platoon (1 realization) needs about ...
        """
        from fomas.footprint import check

        try:
            check(self.footprint(R), what=f"{self.name} ({R} realization{'s' * (R != 1)})")
        except ConfigError:  # a part's own table, already named
            raise
        except InputError as exc:
            raise ConfigError(f"{self.source}: {exc}") from None

    def swarm(self) -> Swarm:
        """Build the :class:`~fomas.sim.Swarm` (all parts validated, before any stepping).

        The run's memory is estimated first (:meth:`check_memory`), so a swarm too large
        for this machine is refused before its graph is built. A random graph is drawn
        from ``SeedSequence(seed, spawn_key=(2**31,))``, so the same scenario builds the
        same swarm.

        Returns
        -------
        fomas.swarm.Swarm
            The validated swarm; run it with :func:`fomas.sim.simulate` or
            :func:`fomas.scenario.run.run`.

        Raises
        ------
        ConfigError
            When a part cannot be built from its table, the parts do not fit together,
            or the run would not fit in memory; the message names the table.

        Examples
        --------
        >>> from fomas.scenario import load
        >>> sw = load("platoon").swarm()
        >>> sw.N, sw.M, sw.q
        (6, 2, 0.95)
        """
        self.check_memory()
        sw = self._swarm(self.data)
        self._part("swarm", sw.validate)
        return sw

    def _part(self, name: str, build):
        try:
            return build()
        except ConfigError:
            raise
        except InputError as exc:
            where = f"[{name}]" if name in SCHEMA else "the assembled swarm"
            raise ConfigError(f"{self.source}: {where}: {exc}") from None

    def _topology(self, d: dict, ag: LinearAgents) -> Topology:
        sim, net = d["simulation"], d["network"]
        N, M = net["followers"], net["leaders"]
        rng = np.random.default_rng(np.random.SeedSequence(sim["seed"], spawn_key=(2**31,)))
        kind, w = net["kind"], net["weight"]
        if kind == "random":
            return Topology.random(N, M, net["p"], rng, p_leader=net.get("p_leader"), weight=w)
        if kind == "ring":
            return Topology.ring(N, M, weight=w)
        if kind == "chain":
            return Topology.chain(N, M, weight=w)
        if kind == "k-nearest":
            if "k" not in net:
                raise ConfigError(f"{self.source}: missing key `network.k` (kind = 'k-nearest')")
            pos = list(ag.position_index)
            x0f = self._dist(d["agents"]["x0"], "agents.x0")
            x0l = self._dist(d["leaders"]["x0"], "leaders.x0")
            xf = draw("agents.x0", x0f, rng, (N, ag.n))[:, pos]
            xl = draw("leaders.x0", x0l, rng, (M, ag.n))[:, pos]
            return Topology.k_nearest(xf, xl, net["k"], weight=w)
        if "edges" not in net:
            raise ConfigError(f"{self.source}: missing key `network.edges` (kind = 'edges')")
        return Topology.from_edges(N, M, [tuple(e) for e in net["edges"]])

    def _agents(self, a: dict) -> LinearAgents:
        table = {k: v for k, v in a.items() if k not in ("model", "x0")}
        return registry.build("model", a["model"], table, {})

    def _controller(self, c: dict, sat: dict, n: int, delay: dict | None = None):
        table = {k: v for k, v in c.items() if k != "law"}
        env = {"n": n, "saturation": sat, "delay": delay or {}}
        return registry.build("law", c["law"], table, env)

    def _reference(self, r: dict):
        return registry.build(
            "reference", r["kind"], {k: v for k, v in r.items() if k != "kind"}, {}
        )

    def _trigger(self, t: dict):
        return registry.build("trigger", t["kind"], {k: v for k, v in t.items() if k != "kind"}, {})

    def _delay(self, dl: dict):
        if dl["kind"] == "sinusoid":
            return VaryingDelay.sinusoid(
                dl.get("mean", 0.0), dl.get("amplitude", 0.0), dl.get("omega", 1.0)
            )
        return ConstantDelay(dl["tau"]) if "tau" in dl else None

    def _fault(self, f: dict) -> ActuatorFault:
        return ActuatorFault(
            rho=self._dist(f.get("rho", 1.0), "fault.rho"),
            rho_onset=f.get("rho_onset", 0.0),
            bias=self._dist(f.get("bias", 0.0), "fault.bias"),
            bias_onset=f.get("bias_onset", 0.0),
            bias_signal=_signal(f["bias_signal"]) if "bias_signal" in f else None,
            Delta=f.get("Delta"),
            Delta_onset=f.get("Delta_onset", 0.0),
        )

    def _saturation(self, s: dict) -> Saturation:
        if "limit" in s:
            return Saturation.symmetric(s["limit"])
        return Saturation(s.get("u_min", -np.inf), s.get("u_max", np.inf))

    def _disturbance(self, d: dict) -> Disturbance | None:
        ds = {k: v for k, v in d.items() if k != "channel"}
        return None if ds["kind"] == "none" else Disturbance(_signal(ds), d["channel"])

    def _spoofing(self, items: list) -> tuple[GPSSpoofing, ...]:
        return tuple(
            GPSSpoofing(
                agents=tuple(int(a) for a in g.get("agents", [])),
                bias=g.get("bias", 0.0),
                drift=g.get("drift", 0.0),
                onset=g.get("onset", 0.0),
            )
            for g in items
        )

    def _links(self, lk: dict) -> LinkModel | None:
        if not lk:
            return None
        attacks = tuple(
            FalseData(
                links=tuple((int(a), int(b)) for a, b in fd.get("links", [])),
                value=fd.get("value", 0.0),
                onset=fd.get("onset", 0.0),
            )
            for fd in lk.get("false_data", [])
        )
        return LinkModel(lk.get("packet_loss", 0.0), attacks, lk.get("delay", 0.0))

    def _leaders(self, ld: dict, ag: LinearAgents) -> Leaders:
        ref = _signal(ld["reference"]) if "reference" in ld else None
        return Leaders(ld.get("A", ag.A), ld.get("B"), ref)

    def _swarm(self, d: dict) -> Swarm:
        ag = self._part("agents", lambda: self._agents(d["agents"]))
        nz, sim = d["noise"], d["simulation"]
        parts = {
            "topology": ("network", lambda: self._topology(d, ag)),
            "leaders": ("leaders", lambda: self._leaders(d["leaders"], ag)),
            "controller": (
                "controller",
                lambda: self._controller(d["controller"], d["saturation"], ag.n, d["delay"]),
            ),
            "reference": ("reference", lambda: self._reference(d["reference"])),
            "trigger": ("trigger", lambda: self._trigger(d["trigger"])),
            "fault": ("fault", lambda: self._fault(d["fault"])),
            "saturation": ("saturation", lambda: self._saturation(d["saturation"])),
            "delay": ("delay", lambda: self._delay(d["delay"])),
            "disturbance": ("disturbance", lambda: self._disturbance(d["disturbance"])),
            "sensor_noise": (
                "noise",
                lambda: SensorNoise(nz["sensor_std"]) if "sensor_std" in nz else None,
            ),
            "gps_spoofing": ("gps_spoofing", lambda: self._spoofing(d["gps_spoofing"])),
            "links": ("links", lambda: self._links(d["links"])),
        }
        built = {field: self._part(table, make) for field, (table, make) in parts.items()}
        return self._part(
            "swarm",
            lambda: Swarm(
                agents=ag,
                q=sim["q"],
                sigma=np.asarray(nz["sigma"], dtype=float),
                x0=self._dist(d["agents"]["x0"], "agents.x0"),
                x0_leaders=self._dist(d["leaders"]["x0"], "leaders.x0"),
                alpha=d["network"].get("alpha"),
                divergence_limit=float(sim["divergence_limit"]),
                **built,
            ),
        )


def load(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name, or a TOML file by path.

    Parameters
    ----------
    name_or_path : str
        A name from :func:`shipped` (no suffix), or the path of a TOML file.

    Returns
    -------
    Scenario
        The validated scenario; its ``source`` is the file's path, or its file name for a
        shipped scenario.

    Raises
    ------
    ConfigError
        For an unknown name (with the closest shipped one), a missing or unreadable
        file, a directory, a file that is not UTF-8 or not valid TOML, and any
        content the schema refuses.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> sc = load("example2")
    >>> sc.name, sc.source, sc.data["network"]["followers"], sc.data["simulation"]["q"]
    ('example2', 'example2.toml', 18, 0.85)
    >>> load("example3")
    Traceback (most recent call last):
        ...
    fomas.errors.ConfigError: no scenario named 'example3'; did you mean `example2`?; shipped: ...
    """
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
    if p.is_dir():
        raise ConfigError(f"{name_or_path}: is a directory, not a scenario file (.toml)")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{name_or_path}: not a UTF-8 text file (byte {exc.start}: {exc.reason}); a scenario "
            "is a TOML file"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{name_or_path}: cannot be read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return Scenario(data, str(p) if p.parent != shipped_path("x").parent else p.name, text)

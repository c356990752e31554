"""The scenario file reference: every table and key, generated from the schema itself.

The keys, their type tags, the allowed values of a choice and the defaults come from
:data:`fomas.scenario.schema.SCHEMA`, :data:`~fomas.scenario.schema.DEFAULTS`,
:data:`~fomas.scenario.schema.REQUIRED` and, for the tables whose keys a part declares
(``[agents]``, ``[controller]``, ``[reference]``, ``[trigger]``), from the part itself
through :mod:`fomas.registry` (its fields, defaults and the Parameters section of its
docstring). What a key means and its unit are written here, in :data:`KEY_DOCS`, once
per key of a fixed table; a test checks that every key of the schema has them, so the
reference cannot drift from the code.

The documentation site renders :func:`reference_rst`.
"""

from __future__ import annotations

import inspect
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["KEY_DOCS", "Key", "keys", "reference_rst"]

#: What each key of a fixed table means, ``table: {key: (unit, description)}``; the unit
#: is ``""`` for a dimensionless quantity or a name.
KEY_DOCS: dict[str, dict[str, tuple[str, str]]] = {
    "scenario": {
        "name": ("", "the scenario's name: the default output directory results/NAME"),
        "description": ("", "one line shown by fomas list"),
        "kind": ("", "what the scenario models; 'platoon' adds the spacing figure"),
    },
    "simulation": {
        "q": ("", "the Caputo order of the agents' dynamics, in (0, 1]"),
        "t_end": ("s", "the simulated time"),
        "h": ("s", "the step of the fractional stepper (and of the control loop)"),
        "seed": ("", "the seed every random draw comes from (0 to 2**63 - 1)"),
        "method": (
            "",
            "the fractional stepper: PECE predictor-corrector, product "
            "rectangle, Grunwald-Letnikov or product trapezoid",
        ),
        "save_every": ("steps", "keep every k-th step in results.nc"),
        "history": (
            "",
            "the memory sum: 'direct' (exact, O(N) a step), 'soe' "
            "(sum-of-exponentials compression, O(1) a step) or 'auto'",
        ),
        "start": (
            "",
            "the start correction for non-smooth solutions near t = 0 "
            "('lubich' weights, 'none', or 'auto')",
        ),
        "history_tol": ("", "relative tolerance of the compressed memory ('soe')"),
        "divergence_limit": ("", "a state beyond this magnitude stops the run as diverged"),
    },
    "network": {
        "followers": ("", "the number of followers N"),
        "leaders": ("", "the number of leaders M"),
        "kind": ("", "how the directed graph is made (every follower must be reached by a leader)"),
        "p": ("", "'random': the probability of each follower-follower edge"),
        "p_leader": ("", "'random': the probability of each leader-follower edge (default p)"),
        "k": (
            "",
            "'k-nearest': each follower listens to its k nearest agents, by initial position",
        ),
        "weight": ("", "the edges' weight: one number, or [low, high] drawn uniformly"),
        "edges": (
            "",
            "'edges': the list [src, dst] or [src, dst, weight]; followers are "
            "0..N-1, leaders N..N+M-1",
        ),
        "alpha": (
            "",
            "explicit containment weights (N x M, rows nonnegative and summing "
            "to 1) instead of -L1^{-1} L2",
        ),
    },
    "leaders": {
        "A": ("1/s^q", "the leaders' state matrix A_L (default: the agents' A)"),
        "B": ("", "the input matrix of the leaders' reference input"),
        "reference": ("", "a known input signal the leaders fly (a mission path)"),
        "x0": (
            "state units",
            "the leaders' initial states: a number, a list per state, "
            "or a distribution drawn per realization",
        ),
    },
    "fault": {
        "rho": (
            "",
            "actuator effectiveness in [0, 1] (1: healthy), a number or a "
            "distribution drawn per follower and input",
        ),
        "bias": ("input units", "additive actuator bias f_ib, a number or a distribution"),
        "rho_onset": ("s", "the time the loss of effectiveness starts"),
        "bias_onset": ("s", "the time the bias starts"),
        "bias_signal": ("input units", "a time-varying bias (a signal) added to 'bias'"),
        "Delta": ("1/s^q", "Assumption 4's state-dependent fault: Delta x enters the input"),
        "Delta_onset": ("s", "the time the state-dependent fault starts"),
    },
    "saturation": {
        "limit": ("input units", "symmetric bounds: -limit <= u <= limit (per input or one)"),
        "u_min": ("input units", "the lower bound of each input"),
        "u_max": ("input units", "the upper bound of each input"),
    },
    "delay": {
        "kind": ("", "a constant input delay or a sinusoidal time-varying one"),
        "tau": ("s", "'constant': the input delay (per follower or one)"),
        "mean": ("s", "'sinusoid': the delay's mean"),
        "amplitude": ("s", "'sinusoid': the delay's amplitude (tau' < 1: Assumption 3)"),
        "omega": ("rad/s", "'sinusoid': the delay's angular frequency"),
    },
    "disturbance": {
        "kind": ("", "the deterministic disturbance zeta_i(t): a signal kind, or none"),
        "channel": ("", "where it enters: the whole state (eq. 1) or the input channel (matched)"),
        "value": ("state or input units", "'constant' and 'step': the value"),
        "amplitude": ("state or input units", "'sinusoid': the amplitude"),
        "omega": ("rad/s", "'sinusoid': the angular frequency"),
        "phase": ("rad", "'sinusoid': the phase"),
        "offset": ("state or input units", "'sinusoid': a constant added"),
        "t0": ("s", "'step': the time of the step"),
        "terms": ("", "'sum': the list of signals added"),
    },
    "noise": {
        "sigma": ("state units/sqrt(s)", "Brownian intensity sigma of sigma dW (needs q > 1/2)"),
        "sensor_std": ("state units", "the standard deviation of Gaussian measurement noise"),
    },
    "gps_spoofing": {
        "agents": ("", "the followers whose measured position is spoofed"),
        "bias": ("m", "the bias added to the measured position"),
        "drift": ("m/s", "the rate at which the bias grows after the onset"),
        "onset": ("s", "the time the attack starts"),
    },
    "links": {
        "packet_loss": (
            "",
            "the probability a message is lost (the receiver keeps the last one), per edge or one",
        ),
        "delay": ("s", "the transport delay of the messages"),
        "false_data": ("", "false-data injections on links, one table per attack"),
    },
    "links.false_data": {
        "links": ("", "the attacked edges [src, dst]"),
        "value": ("state units", "what is added to the delivered value (one or per state)"),
        "onset": ("s", "the time the injection starts"),
    },
    "compare": {
        "C": ("", "fomas compare's sliding surface s = C e of the sliding-mode rows"),
        "K": ("1/s", "the rows' surface gain"),
        "eta": ("", "the rows' switching gain"),
        "gamma_rho": ("", "adaptation gain of the effectiveness estimate"),
        "gamma_f": ("", "adaptation gain of the bias estimate"),
        "gamma_d": ("", "adaptation gain of the disturbance estimate"),
        "rho_min": ("", "the projection's lower bound of the effectiveness estimate"),
        "H": ("", "Theorem 1's delay term gain"),
        "boundary_layer": ("", "the width replacing sign(s) by a saturation"),
    },
}

_PART_TABLES = {
    "agents": "model",
    "controller": "law",
    "reference": "reference",
    "trigger": "trigger",
}


@dataclass(frozen=True)
class Key:
    """One key of a scenario file, as the reference lists it.

    Parameters
    ----------
    table : str
        The table, dotted for a nested one (``"links.false_data"``).
    key : str
        The key's name.
    type : str
        Its type tag (``number``, ``integer``, ``matrix``, ``dist``, ...).
    allowed : tuple of str
        The allowed values of a choice (empty otherwise).
    default : str
        The default as text; ``"required"`` when the file must give it, ``""`` when it
        has none (the key is optional and absent means off).
    unit : str
        The unit (``""``: dimensionless or a name).
    description : str
        What it means.
    kinds : tuple of str
        For a key only some kinds of the table take: those kinds (empty: every kind).

    Examples
    --------
    >>> k = next(k for k in keys() if (k.table, k.key) == ("simulation", "h"))
    >>> k.type, k.unit, k.default
    ('number', 's', 'required')
    """

    table: str
    key: str
    type: str
    allowed: tuple[str, ...]
    default: str
    unit: str
    description: str
    kinds: tuple[str, ...] = ()


def _text(v: Any) -> str:
    """A default as it is written in a scenario file (TOML)."""
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_text(x) for x in v) + "]"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, str):
        return repr(v).replace("'", '"')
    return str(v)


def _part_docs(obj: Any) -> dict[str, str]:
    """Each parameter's description from the Parameters section of a numpydoc docstring.

    Entries are ``name : type`` lines at the section's indentation, each followed by
    its indented description; a line underlined with dashes starts the next section.
    """
    lines = (inspect.getdoc(obj) or "").splitlines()
    out: dict[str, str] = {}
    try:
        k = next(
            i
            for i in range(len(lines) - 1)
            if lines[i].strip() == "Parameters" and set(lines[i + 1].strip()) == {"-"}
        )
    except StopIteration:
        return out
    names: list[str] = []
    desc: list[str] = []

    def flush() -> None:
        for name in names:
            out[name] = " ".join(" ".join(desc).split())

    for i in range(k + 2, len(lines)):
        line = lines[i]
        if i + 1 < len(lines) and line.strip() and set(lines[i + 1].strip()) == {"-"}:
            break  # the next section
        if line and not line[0].isspace():
            flush()
            names = [n.strip() for n in line.split(" : ")[0].split(",") if n.strip()]
            desc = []
        elif line.strip():
            desc.append(line.strip())
    flush()
    return out


def keys() -> list[Key]:
    """Every key of a scenario file: the fixed tables, then the parts' own keys.

    Returns
    -------
    list of Key
        In the schema's order of tables; a part table lists its selector, the keys
        every kind takes, then each kind's own keys.

    Examples
    --------
    >>> ks = keys()
    >>> sorted({k.table for k in ks})[:4]
    ['agents', 'compare', 'controller', 'delay']
    >>> any(k.table == "trigger" and k.key == "delta" for k in ks)
    True
    """
    from fomas import registry
    from fomas.scenario import schema as S  # noqa: N812 - the schema's tables, short

    out: list[Key] = []
    for table, spec in S.SCHEMA.items():
        if table in _PART_TABLES:
            out.extend(_part_keys(table, registry, S))
            continue
        if isinstance(spec, list):  # an array of tables
            spec, where = spec[0], table
        else:
            where = table
        kinds = S.KIND_KEYS.get(table)
        for key, tag in spec.items():
            if isinstance(tag, list):  # a nested array of tables
                out.append(_fixed(where, key, "array of tables", (), S, kinds))
                for sub, subtag in tag[0].items():
                    out.append(_fixed(f"{where}.{key}", sub, subtag, (), S, None))
                continue
            allowed = tuple(tag) if isinstance(tag, tuple) else ()
            out.append(_fixed(where, key, "choice" if allowed else tag, allowed, S, kinds))
    return out


def _fixed(table: str, key: str, tag: str, allowed: tuple[str, ...], S: Any, kinds) -> Key:
    unit, desc = KEY_DOCS.get(table, {}).get(key, ("", ""))
    top = table.split(".")[0]
    if key in S.REQUIRED.get(top, ()) and "." not in table:
        default = "required"
    else:
        d = S.DEFAULTS.get(top, {})
        default = _text(d.get(key)) if isinstance(d, dict) and "." not in table else ""
    takes: tuple[str, ...] = ()
    if kinds is not None:
        selector, own = kinds
        if key != selector:
            takes = tuple(k for k, ks in own.items() if key in ks)
            if len(takes) == len(own):
                takes = ()
    return Key(table, key, tag, allowed, default, unit, desc, takes)


def _part_keys(table: str, registry: Any, S: Any) -> list[Key]:
    kind, selector, extra = S.PART_TABLES[table]
    names = registry.names(kind)
    default_name = S.DEFAULTS.get(table, {}).get(selector)
    out = [
        Key(
            table,
            selector,
            "choice",
            tuple(names),
            _text(default_name),
            "",
            f"which {kind} (a built-in or a plug-in registered under fomas.{kind}s)",
        )
    ]
    for key, tag in extra.items():
        d = S.DEFAULTS.get(table, {}).get(key)
        unit, desc = KEY_DOCS.get("leaders", {}).get(key, ("", ""))
        out.append(Key(table, key, tag, (), _text(d), unit, desc.replace("leaders'", "followers'")))
    for name in names:
        docs = _part_docs(registry.get(kind, name))
        defaults = registry.defaults(kind, name)
        for key, tag in registry.keys(kind, name).items():
            d = defaults.get(key)
            text = "required" if d is registry.REQUIRED else _text(d)
            out.append(Key(table, key, tag, (), text, "", docs.get(key, ""), (name,)))
    return out


def _cell(s: str) -> str:
    """A table cell: reStructuredText, inline literals kept, stray ``*`` and ``|`` escaped."""
    parts = re.split(r"(``[^`]+``)", s)
    for i in range(0, len(parts), 2):  # the text between the literals
        parts[i] = parts[i].replace("*", "\\*").replace("|", "\\|")
    return "".join(parts) or " "


def reference_rst() -> str:
    """The reference as reStructuredText: one section and table per scenario table.

    Returns
    -------
    str
        The text the documentation site renders (``docs/scenario-reference``).

    Examples
    --------
    >>> text = reference_rst()
    >>> "``[simulation]``" in text and "history_tol" in text
    True
    """
    out: list[str] = []
    by_table: dict[str, list[Key]] = {}
    for k in keys():
        by_table.setdefault(k.table, []).append(k)
    for table, ks in by_table.items():
        bracket = "[[" if table in ("gps_spoofing", "links.false_data") else "["
        close = "]]" if bracket == "[[" else "]"
        title = f"``{bracket}{table}{close}``"
        out += [title, "-" * len(title), ""]
        out += [".. list-table::", "   :header-rows: 1", "   :widths: 16 12 18 12 10 32", ""]
        out += [
            "   * - key",
            "     - type",
            "     - allowed",
            "     - default",
            "     - unit",
            "     - meaning",
        ]
        for k in ks:
            allowed = ", ".join(f'"{a}"' for a in k.allowed)
            desc = k.description
            if k.kinds:
                desc = f"({', '.join(k.kinds)}) {desc}"
            cells = [f"``{k.key}``", k.type, allowed, k.default, k.unit, desc]
            out.append(f"   * - {cells[0]}")
            out += [f"     - {_cell(c)}" for c in cells[1:]]
        out.append("")
    return "\n".join(out)

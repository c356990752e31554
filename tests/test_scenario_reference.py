"""The scenario file reference is generated from the schema and covers every key."""

from __future__ import annotations

from fomas import registry
from fomas.scenario import schema
from fomas.scenario.reference import KEY_DOCS, keys, reference_rst


def test_every_key_of_the_schema_is_listed_with_a_meaning():
    listed = {(k.table, k.key) for k in keys()}
    for table, spec in schema.SCHEMA.items():
        body = spec[0] if isinstance(spec, list) else spec
        for key, tag in body.items():
            assert (table, key) in listed, (table, key)
            if isinstance(tag, list):
                for sub in tag[0]:
                    assert (f"{table}.{key}", sub) in listed
    blank = [(k.table, k.key, k.kinds) for k in keys() if not k.description.strip()]
    assert not blank, f"keys without a meaning: {blank}"


def test_the_written_meanings_name_only_keys_that_exist():
    listed = {(k.table, k.key) for k in keys()}
    for table, docs in KEY_DOCS.items():
        for key in docs:
            assert (table, key) in listed, f"KEY_DOCS has {table}.{key}, the schema has not"


def test_part_keys_and_defaults_come_from_the_parts():
    ks = {(k.table, k.key, k.kinds): k for k in keys()}
    eq4 = ks[("trigger", "delta", ("eq4",))]
    assert eq4.default == str(registry.defaults("trigger", "eq4")["delta"])
    assert "threshold" in eq4.description
    law = ks[("controller", "law", ())]
    assert set(law.allowed) == set(registry.names("law"))
    assert ks[("simulation", "q", ())].default == "required"
    assert ks[("simulation", "h", ())].unit == "s"


def test_the_rst_has_one_section_per_table():
    text = reference_rst()
    for table in schema.SCHEMA:
        bracket = "[[" if isinstance(schema.SCHEMA[table], list) else "["
        assert f"``{bracket}{table}" in text
    # that the text renders without a warning is checked by the docs build (sphinx -W)

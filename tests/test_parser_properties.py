"""Property-based tests (hypothesis) of the input parsers: scene, materials, law and dump files built
from a valid file with one value replaced by an arbitrary one (any TOML/JSON type, NaN and infinity
included), truncated, or made of arbitrary bytes, give a valid object or a clean InputError, never
another exception. Derandomised, 50 examples each, so that a run is quick and repeatable."""

import json
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridgran.config import materials as materials_module
from hybridgran.config import scene as scene_module
from hybridgran.config.materials import Materials, load_materials
from hybridgran.config.scene import Scene, load_scene, scene_path
from hybridgran.constitutive.lawfile import Law, default_law_path
from hybridgran.errors import InputError
from hybridgran.io.dumps import Frame, iter_frames

FAST = settings(max_examples=50, deadline=None, derandomize=True)
SNIPPET = Path(__file__).resolve().parents[1] / "lammps_inputs" / "dump_snippet"
GLASS_BEADS = Path(materials_module.__file__).parents[1] / "data" / "materials" / "glass_beads.toml"

text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)  # encodable as UTF-8
scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), text)
json_values = st.recursive(
    scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(text, inner, max_size=3)
)
toml_values = st.recursive(
    st.one_of(st.booleans(), st.integers(), st.floats(), text),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(text, inner, max_size=3),
    max_leaves=6,
)


def toml_literal(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string takes JSON's escapes
    if isinstance(value, list):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_literal(v)}" for k, v in value.items()) + "}"


def toml_text(nested):
    lines = []
    for section, body in nested.items():
        lines.append(f"[{section}]")
        lines += [f"{json.dumps(key)} = {toml_literal(value)}" for key, value in body.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("properties")


def either(make, kind):
    """``make()`` gives a ``kind`` or raises InputError; any other exception fails the test."""
    try:
        result = make()
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc).strip()
        return None
    assert isinstance(result, kind)
    return result


def with_value(path, key, value):
    nested = tomllib.loads(Path(path).read_text())
    section, name = key.split(".", 1)
    nested.setdefault(section, {})[name] = value
    return toml_text(nested)


@FAST
@given(key=st.sampled_from(sorted(scene_module.SCHEMA)), value=toml_values)
def test_a_scene_with_any_value_is_a_scene_or_an_input_error(scratch, key, value):
    path = scratch / "scene.toml"
    path.write_text(with_value(scene_path("one-sided"), key, value))
    either(lambda: load_scene(path), Scene)


@FAST
@given(key=st.sampled_from(sorted(scene_module.SCHEMA)), value=text)
def test_any_set_override_is_a_scene_or_an_input_error(key, value):
    either(lambda: load_scene("one-sided", [f"{key}={value}"]), Scene)


@FAST
@given(key=st.sampled_from(sorted(materials_module.SCHEMA)), value=toml_values)
def test_materials_with_any_value_are_materials_or_an_input_error(scratch, key, value):
    path = scratch / "materials.toml"
    path.write_text(with_value(GLASS_BEADS, key, value))
    either(lambda: load_materials(path), Materials)


@FAST
@given(data=st.binary(max_size=200))
def test_any_bytes_as_scene_materials_or_law_give_an_input_error_or_an_object(scratch, data):
    path = scratch / "any"
    path.write_bytes(data)
    either(lambda: load_scene(path), Scene)
    either(lambda: load_materials(path), Materials)
    either(lambda: Law.load(path), Law)


def law_paths(node, prefix=()):
    """Every path into the law's JSON (dict keys and list indices), the root's children first."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield (*prefix, key)
        yield from law_paths(child, (*prefix, key))


DEFAULT_LAW = json.loads(default_law_path().read_text())
LAW_PATHS = sorted(law_paths(DEFAULT_LAW), key=lambda p: (len(p), str(p)))


@FAST
@given(where=st.sampled_from(LAW_PATHS), value=json_values | st.just(KeyError))
def test_a_law_with_any_value_or_a_key_removed_is_a_law_or_an_input_error(where, value):
    data = json.loads(json.dumps(DEFAULT_LAW))
    node = data
    for key in where[:-1]:
        node = node[key]
    if value is KeyError:
        del node[where[-1]]
    else:
        node[where[-1]] = value
    either(lambda: Law(data, source="law"), Law)


def dump_tokens(name):
    """The dump's text as alternating words and the whitespace between them."""
    return re.split(r"(\s+)", (SNIPPET / name).read_text())


@FAST
@given(
    name=st.sampled_from(["atoms.dump", "contacts.dump"]),
    where=st.floats(0, 1),
    token=st.one_of(text, st.sampled_from(["nan", "inf", "-1", "1e400", "ITEM:", "\n", ""])),
    cut=st.booleans(),
)
def test_a_dump_with_any_token_replaced_or_cut_gives_frames_or_an_input_error(scratch, name, where, token, cut):
    tokens = dump_tokens(name)
    k = min(int(where * len(tokens)), len(tokens) - 1) // 2 * 2  # a word, not the whitespace after it
    tokens = tokens[:k] if cut else [*tokens[:k], token, *tokens[k + 1 :]]
    path = scratch / name
    path.write_text(" ".join(tokens))
    frames = either(lambda: list(iter_frames(path, name.split(".")[0])), list)
    assert frames is None or all(isinstance(f, Frame) for f in frames)


@FAST
@given(where=st.floats(0, 1), byte=st.integers(0, 255), cut=st.booleans())
def test_a_checkpoint_with_any_byte_changed_or_cut_is_read_intact_or_refused(scratch, where, byte, cut):
    import numpy as np

    from hybridgran.io import checkpoint

    path = scratch / "checkpoint.npz"
    arrays = {"pos": np.arange(12.0).reshape(6, 2), "ids": np.arange(6)}
    checkpoint.write(path, {"t": 0.1, "nested": [1, None, "x"]}, arrays)
    data = bytearray(path.read_bytes())
    k = min(int(where * len(data)), len(data) - 1)
    data = data[:k] if cut else data[:k] + bytes([byte]) + data[k + 1 :]
    path.write_bytes(bytes(data))
    try:
        meta, back = checkpoint.read(path)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    assert meta == {"t": 0.1, "nested": [1, None, "x"]}  # read back only as written
    assert back.keys() == arrays.keys() and all(np.array_equal(back[k], arrays[k]) for k in arrays)

"""Property-based: random TOML values thrown at the scenario and parameter loaders raise only InputError."""

import math

from hypothesis import given, settings, strategies as st

from exo_mj import scenario as scn
from exo_mj.errors import InputError
from exo_mj.hydraulics.params import SECTIONS, params_from_dict

values = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                   st.lists(st.floats(allow_nan=True), max_size=4), st.dictionaries(st.text(max_size=4), st.integers(),
                                                                                   max_size=2))
sections = st.sampled_from([s for s in scn.SCHEMA] + ["bogus"])


def _keys(sec):
    return st.sampled_from(list(scn.SCHEMA.get(sec, {"x": None})) + ["not_a_key"])


@st.composite
def scenario_dicts(draw):
    out = {}
    for _ in range(draw(st.integers(1, 4))):
        sec = draw(sections)
        key = draw(_keys(sec))
        val = draw(values)
        if sec == "":
            out[key] = val
        else:
            out.setdefault(sec, {})
            if isinstance(out[sec], dict):
                out[sec][key] = val
    return out


@settings(max_examples=300, deadline=None)
@given(scenario_dicts())
def test_scenario_loader_raises_only_input_errors(data):
    try:
        sc = scn.validate(data, "fuzz.toml")
    except InputError as exc:
        assert exc.oneline().startswith("fuzz.toml: ")
        return
    checked = 0
    for sec, specs in scn.SCHEMA.items():  # accepted values are inside their declared ranges
        values = sc.top_level() if sec == "" else getattr(sc, sec).as_dict()
        for k, v in values.items():
            spec = specs[k]
            if spec["kind"] == "float":
                assert math.isfinite(v) and spec["lo"] <= v <= spec["hi"]
            checked += 1
    assert checked == sum(len(specs) for specs in scn.SCHEMA.values())


@st.composite
def param_dicts(draw):
    sec = draw(st.sampled_from(list(SECTIONS) + ["cylinder", "nope"]))
    if sec == "cylinder":
        jt = draw(st.sampled_from(["knee", "hip", "wrist"]))
        return {sec: {jt: {draw(st.sampled_from(["bore", "rod_diameter", "stroke", "x"])): draw(values)}}}
    import dataclasses

    names = [f.name for f in dataclasses.fields(SECTIONS[sec])] if sec in SECTIONS else ["y"]
    return {sec: {draw(st.sampled_from(names + ["zzz"])): draw(values)}}


@settings(max_examples=300, deadline=None)
@given(param_dicts())
def test_parameter_loader_raises_only_input_errors(data):
    try:
        params_from_dict(data, "fuzz_params.toml")
    except InputError as exc:
        assert exc.oneline().startswith("fuzz_params.toml: ")

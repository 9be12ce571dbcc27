"""The extension points of docs/architecture.md work as documented: a new gait is one function and one registry
line, and is then a scenario mode; the registries are what the scenario schema allows."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from exo_mj import motion
from exo_mj import scenario as scn
from exo_mj.errors import InputError
from exo_mj.hydraulics.integrators import INTEGRATORS
from exo_mj.modes import MODES

DOC = Path(__file__).resolve().parent.parent / "docs" / "architecture.md"


@pytest.fixture
def march_gait():
    """The worked example of docs/architecture.md, executed from the document's own code block."""
    block = re.search(r"```python\n(@gait\(\"march\"\).*?)```", DOC.read_text(), re.S).group(1)
    namespace = dict(vars(motion))
    exec(compile(block, str(DOC), "exec"), namespace)  # registers "march" in motion.GAITS
    yield motion.GAITS["march"]
    del motion.GAITS["march"]


def test_schema_choices_are_the_registry_keys():
    assert scn.choices_of(scn.SCHEMA[""]["mode"]) == tuple(MODES)
    assert set(MODES) == {"standup", "walk", "paper_standup", "paper_walk"}
    assert scn.choices_of(scn.SCHEMA["sim"]["integrator"]) == tuple(INTEGRATORS) == ("rosw", "rk4", "merson")


def test_a_new_gait_is_a_new_mode(march_gait):
    from exo_mj.modes.body_runs import build_body_simulation

    assert "march" in MODES and MODES["march"].has_body
    sc = scn.load(scn.resolve_path("scenarios/standup.toml"), ['mode="march"', "duration=0.4", "body.payload=0.0",
                                                               "body.heel_support=0.0"])
    model, ref, sim = build_body_simulation(sc)
    assert ref.qpos.shape == (len(ref.t), model.nq) and ref.lengths.shape == (len(ref.t), 10)
    hip = model.jnt_qposadr[model.joint("left_hip").id]
    assert np.ptp(ref.qpos[:, hip]) == pytest.approx(0.4 * (1 - math.cos(2 * math.pi * 0.4 / 1.6)) / 2, rel=1e-2)


def test_an_unregistered_mode_is_refused_naming_the_allowed_ones():
    with pytest.raises(InputError, match="one of standup, walk, paper_standup, paper_walk"):
        scn.load(scn.resolve_path("scenarios/standup.toml"), ['mode="march"'])

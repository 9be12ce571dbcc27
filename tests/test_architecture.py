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


def test_compile_cache_is_keyed_by_what_compiled_code_can_see(tmp_path, monkeypatch):
    """numba's cache checks only a dispatcher's own file; exo_mj keys its cache directory by the numba files and all
    they import from the package (a layout constant inlined into a kernel must invalidate it), not by the rest; the
    key kept for a package state (by its files' times and sizes) is the one its files' bytes give."""
    import shutil

    import exo_mj

    root = Path(exo_mj.__file__).resolve().parent
    sources = {p.relative_to(root).as_posix() for p in exo_mj.kernel_sources(root)}
    compiled = {p.relative_to(root).as_posix() for p in root.rglob("*.py") if exo_mj._COMPILED.search(p.read_bytes())}
    assert {"hydraulics/rosw.py", "hydraulics/components.py", "coupling_kernels.py"} <= compiled <= sources
    assert "hydraulics/layout.py" in sources  # no numba code of its own, read by the kernels as globals
    assert not {"plots.py", "cli.py", "paper/document.py"} & sources
    copy = tmp_path / "exo_mj"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    key = exo_mj._numba_cache_dir(copy)
    assert key == str(tmp_path / "numba" / exo_mj._sources_digest(copy)[:16])
    assert len(list((tmp_path / "numba" / "sources").iterdir())) == 1 and exo_mj._numba_cache_dir(copy) == key
    with open(copy / "plots.py", "a") as f:
        f.write("\n# an edit compiled code cannot see\n")
    assert exo_mj._numba_cache_dir(copy) == key
    with open(copy / "hydraulics" / "layout.py", "a") as f:
        f.write("\n# an edit of a file the kernels import\n")
    assert exo_mj._numba_cache_dir(copy) != key

"""The corpus of public arms (tests/data/corpus.json, issue 19 section 4):
each file parses in Drake as published, its masses are physical, and the
chain from the world to its end effector is the one the corpus records,
with the movable joints it records off that chain.  Parsing only: fast."""

import json
import re
from pathlib import Path

import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex

DATA = Path(__file__).parent / "data"
CORPUS = json.loads((DATA / "corpus.json").read_text())["arms"]


def parsed(arm: dict) -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.001)
    Parser(plant).AddModels(str(DATA / arm["file"]))
    plant.Finalize()
    return plant


def chain_joints(plant: MultibodyPlant, frame: str) -> list:
    """The movable joints from the world out to ``frame``, inboard first
    (a root body the file leaves free has a floating joint: not counted)."""
    inboard = {plant.get_joint(j).child_body().index(): plant.get_joint(j) for j in plant.GetJointIndices()}
    body, joints = plant.GetFrameByName(frame).body(), []
    while body.index() != plant.world_body().index():
        joint = inboard[body.index()]
        if joint.num_velocities() and not joint.type_name().endswith("floating"):
            joints.append(joint)
        body = joint.parent_body()
    return joints[::-1]


@pytest.mark.parametrize("arm", CORPUS, ids=lambda arm: arm["name"])
def test_each_corpus_arm_parses_with_physical_masses_and_its_chain(arm):
    plant = parsed(arm)
    chain = chain_joints(plant, arm["end_effector"])
    assert len(chain) >= 4 and len(chain) == arm["chain_joints"], [j.name() for j in chain]
    for joint in chain:
        assert joint.type_name() in ("revolute", "prismatic"), joint.name()
        # each link the chain moves (with what is welded to it) has mass
        assert sum(b.default_mass() for b in plant.GetBodiesWeldedTo(joint.child_body())) > 0, joint.name()
    bodies = [plant.get_body(BodyIndex(b)) for b in range(1, plant.num_bodies())]     # all but the world
    assert all(body.default_mass() >= 0 for body in bodies)
    assert sum(body.default_mass() for body in bodies) > 0
    on_chain = {joint.name() for joint in chain}
    off_chain = [plant.get_joint(j).name() for j in plant.GetJointIndices()
                 if plant.get_joint(j).num_velocities() and not plant.get_joint(j).type_name().endswith("floating")
                 and plant.get_joint(j).name() not in on_chain]
    assert sorted(off_chain) == sorted(arm["off_chain"])


@pytest.mark.parametrize("arm", CORPUS, ids=lambda arm: arm["name"])
def test_each_corpus_file_loads_offline(arm):
    # meshes (visual and collision) are not available offline: none is left,
    # nor a package:// URI to resolve (comments aside)
    text = re.sub(r"<!--.*?-->", "", (DATA / arm["file"]).read_text(), flags=re.S)
    assert "<mesh" not in text and "package://" not in text and "<visual" not in text


def test_the_corpus_lists_every_arm_in_tests_data_from_at_least_seven_makers():
    folders = {path.name for path in DATA.iterdir() if path.is_dir()}
    assert folders == {arm["file"].split("/")[0] for arm in CORPUS}
    assert len(CORPUS) >= 12 and len({arm["maker"] for arm in CORPUS}) >= 7
    readme = (DATA / "README.md").read_text()
    for folder in folders:
        assert f"| `{folder}/` |" in readme, folder      # its source and licence recorded

"""The MuJoCo cell (shokunin/engines/mujoco): every shipped scene's model compiles, and its
physics does what the drivers will rely on. Simulated time only."""

import mujoco
import pytest

from shokunin.engines.mujoco.mjcf import CAMERA, cell_model
from shokunin.runtime.clock import STEP_S
from shokunin.scene import SCENES, load_scene

SHIPPED = sorted(path.stem for path in SCENES.glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scene_compiles(name):
    scene = load_scene(name)
    model, ids = cell_model(scene)
    assert model.opt.timestep == STEP_S
    assert len(ids.arm_qpos) == len(ids.arm_actuators) == len(ids.arm_joints) > 0
    assert set(ids.bodies) == {pen.name for pen in scene.pens} | ({scene.part.name} if scene.part else set())
    assert ids.camera == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA) >= 0
    for obj in scene.objects:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, obj.name) >= 0

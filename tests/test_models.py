"""The MJCF models, as MuJoCo Menagerie tests its models: each asset compiles on its own and steps under random
controls without a MuJoCo warning and with a finite state; the composed rig does the same with every
catalogue object on the table."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rig.config import Config
from rig.model.objects import catalog, load_object
from rig.model.scene import GRIPPER_XML, RIG_XML, UR5_XML, build_scene, quiet_mujoco

WARNINGS = [w for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"]


def step_under_noise(model: mujoco.MjModel, data: mujoco.MjData, seconds: float, seed: int) -> None:
    """Step with controls drawn uniformly inside their ranges, redrawn every 50 ms; assert no warning."""
    rng = np.random.default_rng(seed)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    limited = model.actuator_ctrllimited.astype(bool)
    chunk = max(1, int(round(0.05 / model.opt.timestep)))
    for _ in range(int(seconds / 0.05)):
        ctrl = np.where(limited, rng.uniform(lo, hi), rng.normal(0.0, 0.1, model.nu))
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, chunk)
    fired = {w.name: data.warning[w].number for w in WARNINGS if data.warning[w].number}
    assert not fired, fired
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


@pytest.mark.parametrize("path", [UR5_XML, GRIPPER_XML, RIG_XML], ids=lambda p: p.name)
def test_each_asset_steps_under_noise_without_warnings(path):
    with quiet_mujoco():
        model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    step_under_noise(model, data, 2.0, seed=0)


def test_the_composed_rig_steps_under_noise_with_every_object():
    cfg = Config().validate()
    for row in catalog():
        scene = build_scene(cfg, load_object(row["name"]))
        d = scene.data
        # arm references jittered about home (the tcp stays above the object standing under it: knocking it
        # over would be a collision, not a model fault), the gripper anywhere in its 0..255 range
        rng = np.random.default_rng(row["id"])
        for _ in range(20):
            d.ctrl[scene.arm_actuator_ids] = scene.home_qpos + rng.normal(0.0, 0.03, 6)
            d.ctrl[scene.gripper_actuator_id] = rng.uniform(0.0, 255.0)
            scene.step(25)
        fired = {w.name: d.warning[w].number for w in WARNINGS if d.warning[w].number}
        assert not fired, (row["name"], fired)
        assert np.all(np.isfinite(d.qpos)), row["name"]
        z = scene.world_T_object()[2, 3]
        assert -0.01 < z < 0.5, (row["name"], z)        # resting on the table, not through it

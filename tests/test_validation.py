"""Outcomes known without the simulation (rig/validation/obvious.py): centred grasps across the narrow
dimension near the centre of mass succeed and hold; the same grasps 10 cm beside or 15 cm above fail. A few of
them at the rig's step and at half of it; the whole suite (20 objects, side and top, 100 N and 235 N, 3 seeds)
in the slow tier."""

from __future__ import annotations

import numpy as np
import pytest

from rig.config import Config
from rig.model.objects import catalog, load_object
from rig.validation.obvious import grasps_for_placement, is_round, run_suite
from rig.validation.variants import variants

IDEAL = Config().replace(errors={"preset": "ideal"})
HALF_STEP = variants(IDEAL)["half step"]


def _check(outcomes, min_executed_holds=1):
    holds = [o for o in outcomes if o.executed and o.expect_hold]
    assert len(holds) >= min_executed_holds, f"only {len(holds)} holds could be executed: {outcomes}"
    bad = [o for o in outcomes if not o.as_expected]
    assert not bad, bad


@pytest.mark.parametrize("config", [IDEAL, HALF_STEP], ids=["step", "half step"])
@pytest.mark.parametrize("name, kind", [("diced_tomatoes_can", "top"), ("salt", "side"), ("soap_box", "side")])
def test_obvious_holds_hold_at_the_step_and_at_half_of_it(name, kind, config):
    _check(run_suite([name], forces_n=(100.0,), seeds=(0,), config=config, kinds=(kind,)))


def test_the_suite_has_its_grasps_for_every_object():
    """Every object gets a centred side grasp; the short ones also a top grasp; each with its two misses, and
    the misses 10 cm beyond the side along the closing axis and 15 cm higher."""
    identity = np.eye(4)
    tops = 0
    for row in catalog():
        obj = load_object(row["name"])
        gs = grasps_for_placement(obj, identity)
        kinds = {g.kind for g in gs}
        assert "side" in kinds, row["name"]
        tops += "top" in kinds
        for g in gs:
            centred = next(c for c in gs if c.kind == g.kind and c.variant == "centred")
            T0, T = centred.candidates[0], g.candidates[0]
            if g.variant == "beside":
                assert (T[:3, 3] - T0[:3, 3]) @ T0[:3, 2] >= 0.10
            elif g.variant == "above":
                assert T[2, 3] - T0[2, 3] >= 0.15 - 1e-9
    assert tops >= 5
    assert is_round(load_object("diced_tomatoes_can")) and not is_round(load_object("soap_box"))


@pytest.mark.slow
@pytest.mark.parametrize("name", [row["name"] for row in catalog()])
def test_obvious_outcome_suite(name):
    """The suite for one object: ideal preset, 100 N and 235 N, seeds 0-2."""
    _check(run_suite([name], forces_n=(100.0, 235.0), seeds=(0, 1, 2), config=IDEAL))


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["obvious", "--forces", "500"], ["obvious", "--seeds", "x"],
                                  ["obvious", "--objects", "nosuch"], ["mechanics", "--forces", "abc"],
                                  ["convergence", "--objects", "nosuch"]])
def test_validation_commands_refuse_bad_input_with_one_error_line(argv):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", f"rig.validation.{argv[0]}", *argv[1:]], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "error:" in r.stderr.strip().splitlines()[-1]

"""`rig.dataset.GraspDataset`: a campaign, a run of seeds or the real layout as a map-style dataset. It gives the
samples the study trains on (read from the study's own cache), the study's network inputs, works with torch's
DataLoader and without torch, and the training example of docs/dataset.md runs as written."""

from __future__ import annotations

import importlib
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.campaign.journal import read_journal
from rig.campaign.runner import run_campaign
from rig.campaign.spec import CampaignSpec
from rig.dataset import GraspDataset
from rig.errors import InputError
from rig.study.data import load_samples
from rig.study.representations import build_inputs

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = ("diced_tomatoes_can", "salt")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("dataset") / "camp"
    spec = CampaignSpec.from_args(objects=",".join(OBJECTS), attempts=4, upright=2, seed=2, config_path=None, out=out)
    run_campaign(spec, workers=1, progress=False)
    return out


def _same_samples(a, b) -> None:
    for k in ("points", "normals", "grasp_pos", "grasp_quat", "success", "stable", "object_id", "attempt"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_the_dataset_yields_the_samples_and_inputs_the_study_trained_on(campaign, tmp_path):
    pytest.importorskip("torch")
    from rig.cli import main
    out = tmp_path / "study"
    assert main(["study", str(campaign), "--epochs", "1", "--folds", "2", "--width", "small", "--points", "256",
                 "--threads", "1", "--representations", "grasp_frame", "--labels", "stable", "--out", str(out)]) == 0
    caches = sorted((out / "cache").glob("samples-*.npz"))
    assert len(caches) == 1
    said: list[str] = []
    ds = GraspDataset(campaign, n_points=256, seed=0, cache_dir=out / "cache", representation="grasp_frame",
                      progress=said.append)
    assert any("from the cache" in m and caches[0].name in m for m in said)     # the study's own samples
    results = json.loads((out / "results.json").read_text())
    assert len(ds) == len(results["fold_of_sample"])
    # the same as a fresh load without any cache, and one sample per labelled attempt of the journal
    fresh = GraspDataset(campaign, n_points=256, seed=0)
    _same_samples(ds.samples, fresh.samples)
    valid = [r for r in read_journal(campaign) if r.invalid is None]
    assert len(ds) == len(valid) and ds.object_names == {7: "diced_tomatoes_can", 19: "salt"}
    xyz, feats, _ = build_inputs("grasp_frame", ds.samples, gripper_points=256, gripper_seed=0)
    by_id = {(r.object_id, r.attempt): r for r in valid}
    for i in range(len(ds)):
        item = ds[i]
        s = ds.samples
        np.testing.assert_array_equal(item["points"], s.points[i])
        np.testing.assert_array_equal(item["normals"], s.normals[i])
        np.testing.assert_array_equal(item["xyz"], xyz[i])
        np.testing.assert_array_equal(item["feats"], feats[i])
        r = by_id[(item["object_id"], item["attempt"])]
        assert item["object"] == r.object and item["index"] == i
        assert item["success"] == float(r.success) and item["stable"] == float(r.success and r.stable)
        np.testing.assert_allclose(item["grasp_position"], r.grasp_pose["position"], atol=1e-6)
        q = np.asarray(r.grasp_pose["orientation"])
        np.testing.assert_allclose(item["grasp_quat"], q if q[3] >= 0 else -q, atol=1e-6)
        assert item["points"].dtype == np.float32 and item["points"].shape == (256, 3)


def test_torchs_dataloader_batches_it_and_subsets_keep_their_rows(campaign):
    torch = pytest.importorskip("torch")
    from torch.utils.data import DataLoader
    ds = GraspDataset(campaign, n_points=128, seed=3, representation="pose")
    part = ds.subset([3, 0, 1])
    assert len(part) == 3 and part[0]["attempt"] == ds[3]["attempt"] and part[0]["object"] == ds[3]["object"]
    batch = next(iter(DataLoader(part, batch_size=3)))
    assert batch["points"].shape == (3, 128, 3) and batch["points"].dtype == torch.float32
    assert batch["pose"].shape == (3, 7) and batch["stable"].dtype == torch.float32
    assert batch["object"] == [ds[3]["object"], ds[0]["object"], ds[1]["object"]]
    np.testing.assert_array_equal(batch["xyz"].numpy(), np.stack([ds[i]["xyz"] for i in (3, 0, 1)]))
    # another seed draws other points: the seed reaches every sample
    assert not np.array_equal(GraspDataset(campaign, n_points=128, seed=4)[0]["points"], ds[0]["points"])


@pytest.mark.slow
def test_a_run_of_seeds_and_the_real_layout_give_the_campaigns_samples(campaign, tmp_path):
    from rig.campaign.export import export_campaign
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    import shutil
    shutil.copytree(campaign, run_dir / "seed_2")
    pooled = GraspDataset(run_dir, n_points=128)
    one = GraspDataset(campaign, n_points=128)
    _same_samples(pooled.samples, one.samples)
    export_campaign(campaign, "supermarket6dof", tmp_path / "ds")
    real = GraspDataset(tmp_path / "ds", n_points=128)
    assert real.source["kind"] == "real" and len(real) == len(one)
    key = sorted(zip(one.samples.object_id.tolist(), one.samples.attempt.tolist(), one.labels("success").tolist(),
                     one.labels("stable").tolist()))
    assert sorted(zip(real.samples.object_id.tolist(), real.samples.attempt.tolist(),
                      real.labels("success").tolist(), real.labels("stable").tolist())) == key


def test_it_works_without_torch_and_refuses_bad_input(campaign, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)            # `import torch` now raises ImportError
    mod = importlib.reload(importlib.import_module("rig.dataset"))
    ds = mod.GraspDataset(campaign, n_points=64, representation="gripper")
    assert ds[0]["xyz"].shape == (128, 3) and ds[-1]["index"] == len(ds) - 1   # the object's and the gripper's
    assert load_samples(campaign, 64, progress=None).points.shape == ds.samples.points.shape
    with pytest.raises(IndexError):
        ds[len(ds)]
    with pytest.raises(TypeError):
        ds["points"]
    with pytest.raises(InputError, match="no such directory"):
        mod.GraspDataset(tmp_path / "nothing")
    with pytest.raises(InputError, match="representation 'pointnet'"):
        mod.GraspDataset(campaign, n_points=64, representation="pointnet")


def test_the_training_example_of_the_docs_runs(campaign, tmp_path, capsys):
    pytest.importorskip("torch")
    doc = (ROOT / "docs" / "dataset.md").read_text()
    section = doc.split("## Training one's own model", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert '"runs/small"' in code and '"runs/cache"' in code
    code = code.replace('"runs/small"', repr(str(campaign))).replace('"runs/cache"', repr(str(tmp_path / "c")))
    exec(compile(code, "docs/dataset.md", "exec"), {"__name__": "example"})
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.fullmatch(r"stable: test accuracy [01]\.\d{3} on \d+ attempts", line), line

"""A campaign as a training set: :class:`GraspDataset`, a map-style dataset for a user's own model.

``GraspDataset(source)`` reads what the grasp-success study reads (:mod:`rig.study.data`), with its caching:

- ``source``: a campaign directory (``run --out DIR``), a run of several seeds (``run --seed 1-3 --out RUN``:
  its campaigns pooled in the order of their seeds) or a directory in the real dataset's layout
  (``grasp_ds/`` or its parent, as ``export`` writes it or as the dataset is published);
- one sample per labelled attempt (an invalid attempt has no labels and gives none): the object's cloud after
  the paper's preprocessing (workspace crop, table plane removed, outliers removed, normals, ``n_points``
  points in random order), the executed grasp, the two labels and the object;
- every random draw of a sample is seeded by (``seed``, object id, attempt), so a sample does not depend on
  the order of loading or on which other samples are loaded; with ``cache_dir`` the samples are stored there as
  one ``.npz`` per source, keyed by the source's files, ``n_points`` and ``seed``, and read back on the next
  load (the study keeps its cache in ``OUT/cache/``: give that directory to reuse it).

``dataset[i]`` is a dict of numpy values (torch's ``DataLoader`` batches it into tensors as it is; torch is not
needed to build or index the dataset):

=================  ==========================================================================================
``points``         (N, 3) float32, the object cloud in ``base_link``, metres
``normals``        (N, 3) float32, unit normals, pointing out of the object
``grasp_position`` (3,) float32, the grasp frame's origin in ``base_link`` (128 mm in front of the gripper base)
``grasp_quat``     (4,) float32, its orientation x y z w (w >= 0); +x approach, z the closing direction
``success``        float32 0 or 1: closed on the object and lifted it (success-but-unstable counts as success)
``stable``         float32 0 or 1: still held after the shake test (success-but-unstable counts as failure)
``object_id``      int, the dataset's object id; ``object`` str its name
``attempt``        int, the attempt within its object (within its campaign for a run of seeds)
``index``          int, the sample's row in the dataset
=================  ==========================================================================================

With ``representation`` (``"pose"``, ``"grasp_frame"`` or ``"gripper"``, the study's three) each item also holds
that representation's network input as the study builds it (:func:`rig.study.representations.build_inputs`):
``xyz`` (N', 3) and ``feats`` (N', C) float32, and for ``"pose"`` the pose vector ``pose`` (7,). ``transform``:
a function applied to each item dict before it is returned.

:meth:`GraspDataset.subset` gives a dataset of some rows (a train/test split); :attr:`GraspDataset.samples` is
the whole set as arrays (:class:`rig.study.data.Samples`), which is what the study trains on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import InputError
from rig.study import REPRESENTATIONS
from rig.study.data import Samples, load_samples
from rig.study.representations import build_inputs

__all__ = ["GraspDataset"]

_ROWS = ("points", "normals", "grasp_pos", "grasp_quat", "success", "stable", "object_id", "attempt", "n_distinct")


class GraspDataset:
    """The samples of a campaign, a run of seeds or the real layout, one per labelled attempt (module docstring)."""

    def __init__(self, source: str | Path, n_points: int = 1024, seed: int = 0, cache_dir: str | Path | None = None,
                 representation: str | None = None, transform: Callable[[dict], Any] | None = None,
                 progress: Callable[[str], None] | None = None):
        self._init(load_samples(source, n_points, seed, cache_dir, progress), representation, transform, seed)

    @classmethod
    def from_samples(cls, samples, representation: str | None = None,
                     transform: Callable[[dict], Any] | None = None, seed: int = 0) -> GraspDataset:
        """A dataset over samples already loaded (:class:`rig.study.data.Samples`)."""
        self = cls.__new__(cls)
        self._init(samples, representation, transform, seed)
        return self

    def _init(self, samples, representation, transform, seed) -> None:
        if representation is not None and representation not in REPRESENTATIONS:
            raise InputError(f"representation {representation!r}: expected one of {', '.join(REPRESENTATIONS)}")
        self.samples = samples
        self.representation = representation
        self.transform = transform
        self.seed = int(seed)            # the gripper cloud's seed, as in the study
        self._inputs: tuple | None = None

    # ------------------------------------------------------------------------------------------- the set
    def __len__(self) -> int:
        return len(self.samples)

    @property
    def n_points(self) -> int:
        return self.samples.n_points

    @property
    def object_names(self) -> dict[int, str]:
        """{object id: name} of the objects in the set."""
        return dict(self.samples.object_names)

    @property
    def source(self) -> dict[str, str]:
        """What was loaded: ``kind`` (campaign, campaigns, real), ``path`` and the digest of its files."""
        return dict(self.samples.source)

    def labels(self, name: str = "success") -> np.ndarray:
        """Every sample's label ``success`` or ``stable`` as (M,) float32."""
        return self.samples.label(name)

    def subset(self, indices: Sequence[int] | np.ndarray) -> GraspDataset:
        """The dataset of these rows, in this order (same representation and transform)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise IndexError(f"subset: an index outside 0..{len(self) - 1}")
        s = self.samples
        part = Samples(**{k: getattr(s, k)[idx] for k in _ROWS}, object_names=dict(s.object_names),
                       source=dict(s.source), dropped=list(s.dropped))
        return GraspDataset.from_samples(part, self.representation, self.transform, self.seed)

    # ------------------------------------------------------------------------------------------ one item
    def _representation_inputs(self) -> tuple:
        if self._inputs is None:
            self._inputs = build_inputs(self.representation, self.samples, gripper_points=self.n_points,
                                        gripper_seed=self.seed)
        return self._inputs

    def __getitem__(self, i: int) -> Any:
        n = len(self)
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"GraspDataset indices are integers, not {type(i).__name__} (use subset for several)")
        if not -n <= i < n:
            raise IndexError(f"index {i} outside a dataset of {n} samples")
        i = int(i) % n
        s = self.samples
        oid = int(s.object_id[i])
        item: dict[str, Any] = {
            "points": s.points[i], "normals": s.normals[i],
            "grasp_position": s.grasp_pos[i].astype(np.float32), "grasp_quat": s.grasp_quat[i].astype(np.float32),
            "success": np.float32(s.success[i]), "stable": np.float32(s.stable[i]),
            "object_id": oid, "object": s.object_name(oid), "attempt": int(s.attempt[i]), "index": i,
        }
        if self.representation is not None:
            xyz, feats, pose = self._representation_inputs()
            item["xyz"], item["feats"] = xyz[i], feats[i]
            if pose is not None:
                item["pose"] = pose[i]
        return self.transform(item) if self.transform is not None else item

    def __repr__(self) -> str:
        rep = f", representation={self.representation!r}" if self.representation else ""
        return (f"GraspDataset({self.source.get('path')!r}: {len(self)} samples of {self.n_points} points, "
                f"{len(self.object_names)} objects{rep})")

"""The grasp-success study of the Supermarket-6DoF paper, on a campaign or on the real dataset's layout.

Toskov and Cosgun, "Supermarket-6DoF: A Real-World Grasping Dataset and Grasp Pose Representation Analysis":
three ways of giving a PointNet++ classifier (Qi et al., NeurIPS 2017) the grasp whose success it predicts
from the object's point cloud, compared by 5-fold cross-validation.

- :mod:`rig.study.data`: samples from a campaign directory or from the real dataset's layout (labels, grasp
  pose, the paper's preprocessed object cloud), cached; :class:`rig.dataset.GraspDataset` is its public face,
  through which the study loads them.
- :mod:`rig.study.representations`: the three network inputs and the 2F-85 gripper point cloud.
- :mod:`rig.study.pointnet2`: the PointNet++ single-scale-grouping classifier (needs torch).
- :mod:`rig.study.train`: folds, training, evaluation, the study driver (needs torch).
- :mod:`rig.study.report`: ``report.md``, ``results.json`` and the plots.

Only ``pointnet2`` and ``train`` import torch (the optional ``study`` extra); the rest is numpy.
"""

REPRESENTATIONS = ("pose", "grasp_frame", "gripper")
LABELS = ("success", "stable")

#: Human-readable names of the representations, as in the paper.
REPRESENTATION_TITLES = {
    "pose": "Append grasp pose",
    "grasp_frame": "Cloud in grasp frame",
    "gripper": "Gripper as point cloud",
}
LABEL_TITLES = {
    "success": "success (success-but-unstable counts as success)",
    "stable": "stable (success-but-unstable counts as failure)",
}

#: The paper's 5-fold cross-validation accuracies on the real dataset (%, mean; +- std where published).
PAPER_ACCURACY: dict[str, dict[str, tuple[float, float | None]]] = {
    "success": {"pose": (64.2, None), "grasp_frame": (73.4, None), "gripper": (77.2, None)},
    "stable": {"pose": (67.3, 1.1), "grasp_frame": (73.0, 1.3), "gripper": (75.2, 1.0)},
}

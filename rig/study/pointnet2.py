"""A PointNet++ classifier with single-scale grouping (SSG), written for this study (needs torch).

Architecture of Qi, Yi, Su and Guibas, "PointNet++: Deep Hierarchical Feature Learning on Point Sets in a
Metric Space" (NeurIPS 2017), classification network with single-scale grouping, as the Supermarket-6DoF
study used it (Toskov and Cosgun): three set-abstraction (SA) layers and three fully connected layers,

- SA1: 512 centroids by farthest-point sampling, ball query of radius 0.2 with at most 32 points, a shared
  MLP (64, 64, 128) on each point's offset from its centroid and its features, max-pooled per ball;
- SA2: 128 of those centroids, radius 0.4, at most 64 points, MLP (128, 128, 256);
- SA3: all 128 points with their coordinates, MLP (256, 512, 1024), max-pooled to the global feature;
- FC 512 and 256 (batch norm, ReLU, dropout 0.4), then one logit. The "append grasp pose" representation
  concatenates its 7-number pose onto the global feature before the first FC layer.

The shared MLPs are 1x1 convolutions in the original; here they are ``Linear`` + ``BatchNorm1d`` + ReLU over the
flattened (batch x centroid x neighbour) rows, the same computation. The ball query keeps the first points
found in index order within the radius and repeats the first of them when fewer are found, as the original
implementation does (the clouds are stored in random order, so that is a random subset of the ball).

Sampling and grouping depend on the point coordinates alone, and every sample's point set is fixed for the
whole study, so :func:`precompute_groups` runs farthest-point sampling and both ball queries once per sample
with numpy; the network then only gathers. That is what makes training on a CPU feasible.

``WIDTHS``: ``full`` is the architecture above; ``small`` (a quarter of the channels, a quarter of the
centroids, half the neighbours) is for quick runs and tests.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from rig.errors import InputError


@dataclass(frozen=True)
class NetSpec:
    """Sampling and grouping geometry and channel widths of the network."""

    npoint1: int = 512
    radius1: float = 0.2
    nsample1: int = 32
    mlp1: tuple[int, ...] = (64, 64, 128)
    npoint2: int = 128
    radius2: float = 0.4
    nsample2: int = 64
    mlp2: tuple[int, ...] = (128, 128, 256)
    mlp3: tuple[int, ...] = (256, 512, 1024)
    fc: tuple[int, ...] = (512, 256)
    dropout: float = 0.4

    def geometry(self) -> tuple:
        return (self.npoint1, self.radius1, self.nsample1, self.npoint2, self.radius2, self.nsample2)

    def as_dict(self) -> dict:
        return asdict(self)


WIDTHS = {
    "full": NetSpec(),
    "small": NetSpec(npoint1=128, nsample1=16, mlp1=(16, 16, 32), npoint2=32, nsample2=32, mlp2=(32, 32, 64),
                     mlp3=(64, 128, 256), fc=(128, 64)),
}


# --------------------------------------------------------------------------------------------------------
# Sampling and grouping, once per sample (numpy)
# --------------------------------------------------------------------------------------------------------


def farthest_point_sample(xyz: np.ndarray, npoint: int) -> np.ndarray:
    """(M, N, 3) -> (M, npoint) indices by farthest-point sampling, each sample starting at its point 0."""
    m, n, _ = xyz.shape
    if npoint > n:
        raise InputError(f"farthest-point sampling of {npoint} points from clouds of {n}")
    x = xyz.astype(np.float32, copy=False)
    idx = np.zeros((m, npoint), np.int64)
    dist = np.full((m, n), np.inf, np.float32)
    cur = np.zeros(m, np.int64)
    rows = np.arange(m)
    for i in range(npoint):
        idx[:, i] = cur
        c = x[rows, cur][:, None, :]
        d = ((x - c) ** 2).sum(axis=2)
        np.minimum(dist, d, out=dist)
        cur = dist.argmax(axis=1)
    return idx


def ball_query(xyz: np.ndarray, centres: np.ndarray, radius: float, nsample: int) -> np.ndarray:
    """(M, N, 3) points, (M, S, 3) centres -> (M, S, nsample) indices of the first points (in index order)
    within ``radius`` of each centre, the first one repeated where fewer are found (a centre that is not one
    of the points and has none within the radius gets its nearest point)."""
    m, n, _ = xyz.shape
    s = centres.shape[1]
    k = min(int(nsample), n)
    out = np.empty((m, s, int(nsample)), np.int64)
    r2 = np.float32(radius) ** 2
    ar = np.arange(n, dtype=np.int64)
    chunk = max(1, int(2e7 // max(1, s * n)))
    for a in range(0, m, chunk):
        p = xyz[a:a + chunk].astype(np.float32, copy=False)
        c = centres[a:a + chunk].astype(np.float32, copy=False)
        d2 = (c ** 2).sum(-1)[:, :, None] + (p ** 2).sum(-1)[:, None, :] - 2.0 * np.einsum("msi,mni->msn", c, p)
        key = np.where(d2 <= r2 + 1e-7, ar, n)
        first = key.min(axis=2)
        none = first == n
        if none.any():
            first[none] = d2.argmin(axis=2)[none]
        sel = np.partition(key, k - 1, axis=2)[:, :, :k] if k < n else key
        sel = np.where(sel == n, first[:, :, None], sel)
        if k < nsample:
            sel = np.concatenate([sel, np.repeat(first[:, :, None], nsample - k, axis=2)], axis=2)
        out[a:a + chunk] = sel
    return out


def precompute_groups(xyz: np.ndarray, spec: NetSpec) -> dict[str, np.ndarray]:
    """The sampling and grouping indices of the two SA layers for every sample of ``xyz`` (M, N, 3).

    ``c1`` (M, S1) centroids of SA1 and ``g1`` (M, S1, K1) their balls (indices into the N points);
    ``c2`` (M, S2) centroids of SA2 and ``g2`` (M, S2, K2) their balls (indices into the S1 centroids).
    """
    n = xyz.shape[1]
    if spec.npoint1 > n:
        raise InputError(f"the network samples {spec.npoint1} centroids from clouds of {n} points")
    c1 = farthest_point_sample(xyz, spec.npoint1)
    x1 = np.take_along_axis(xyz, c1[:, :, None], axis=1)
    g1 = ball_query(xyz, x1, spec.radius1, spec.nsample1)
    c2 = farthest_point_sample(x1, spec.npoint2)
    x2 = np.take_along_axis(x1, c2[:, :, None], axis=1)
    g2 = ball_query(x1, x2, spec.radius2, spec.nsample2)
    return {"c1": c1.astype(np.int32), "g1": g1.astype(np.int32), "c2": c2.astype(np.int32),
            "g2": g2.astype(np.int32)}


# --------------------------------------------------------------------------------------------------------
# The network
# --------------------------------------------------------------------------------------------------------


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, ...) -> (B, ..., C)."""
    b, n, c = x.shape
    off = (idx.long() + (torch.arange(b, device=x.device) * n).view(b, *([1] * (idx.dim() - 1)))).reshape(-1)
    return x.reshape(b * n, c).index_select(0, off).view(*idx.shape, c)


class SharedMLP(nn.Module):
    """Linear + BatchNorm + ReLU layers applied to the last axis of any (..., C) tensor."""

    def __init__(self, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        for w in widths:
            layers += [nn.Linear(c_in, w, bias=False), nn.BatchNorm1d(w), nn.ReLU(inplace=True)]
            c_in = w
        self.net = nn.Sequential(*layers)
        self.c_out = c_in

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return self.net(x.reshape(-1, shape[-1])).view(*shape[:-1], self.c_out)


class SetAbstraction(nn.Module):
    """One SA layer on precomputed centroids and balls: offsets + features -> shared MLP -> max per ball."""

    def __init__(self, c_feat: int, widths: tuple[int, ...]):
        super().__init__()
        self.mlp = SharedMLP(3 + c_feat, widths)

    def forward(self, xyz, feats, centroids, groups):
        new_xyz = _gather(xyz, centroids)                                     # (B, S, 3)
        g_xyz = _gather(xyz, groups) - new_xyz.unsqueeze(2)                   # (B, S, K, 3)
        h = torch.cat([g_xyz, _gather(feats, groups)], dim=-1)                # (B, S, K, 3 + C)
        return new_xyz, self.mlp(h).amax(dim=2)                               # (B, S, C')


class PointNet2SSG(nn.Module):
    """PointNet++ SSG binary classifier; ``forward`` returns one logit per sample (module docstring)."""

    def __init__(self, c_feat: int, pose_dim: int = 0, spec: NetSpec = NetSpec()):
        super().__init__()
        self.spec, self.pose_dim = spec, int(pose_dim)
        self.sa1 = SetAbstraction(c_feat, spec.mlp1)
        self.sa2 = SetAbstraction(spec.mlp1[-1], spec.mlp2)
        self.sa3 = SharedMLP(3 + spec.mlp2[-1], spec.mlp3)
        layers: list[nn.Module] = []
        c = spec.mlp3[-1] + self.pose_dim
        for w in spec.fc:
            layers += [nn.Linear(c, w), nn.BatchNorm1d(w), nn.ReLU(inplace=True), nn.Dropout(spec.dropout)]
            c = w
        layers.append(nn.Linear(c, 1))
        self.head = nn.Sequential(*layers)

    def forward(self, xyz, feats, c1, g1, c2, g2, pose=None) -> torch.Tensor:
        x1, f1 = self.sa1(xyz, feats, c1, g1)
        x2, f2 = self.sa2(x1, f1, c2, g2)
        glob = self.sa3(torch.cat([x2, f2], dim=-1)).amax(dim=1)                # (B, C3)
        if self.pose_dim:
            glob = torch.cat([glob, pose], dim=1)
        return self.head(glob).squeeze(1)


def count_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))

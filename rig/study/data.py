"""Samples for the grasp-success study: labels, grasp pose and the paper's preprocessed object cloud.

Three sources, told apart by what the directory holds:

- **A campaign** (``config.toml``, ``episodes.jsonl``, ``episodes/<object>/<attempt:03d>.mcap``): every valid
  episode of the journal gives its labels and ``grasp_pose``; its cloud is the scan's depth image (from the
  MCAP file) back-projected with the depth camera's calibration and the camera pose of the record, then the
  paper's preprocessing with the campaign's own ``[cloud]`` settings. The ``/scan/points`` topic is not used,
  so files without it work the same.
- **A run of several campaigns** (``run --seed 1-3 --out RUN``: ``RUN/seed_<seed>/``, each a campaign): the
  samples of every campaign, in the order of their seeds, pooled into one set (each campaign's samples are
  made, and cached, exactly as that campaign's alone; an attempt is then (campaign, object, attempt)).
- **The real dataset's layout** (``grasp_ds/`` or its parent; facts §2): ``json_files/<object_id>/<attempt>``
  JSON documents (no extension, or ``.json``) for the labels and ``grasp_pose``; the cloud from
  ``point_clouds_processed/<object_id>/<attempt>.pcd`` when present (the repository's processed clouds:
  object only, with normals), else ``point_clouds/<object_id>/<attempt>.pcd`` (the raw world-frame scan) put
  through the paper's preprocessing with the default settings.

Preprocessing (facts §2, :func:`rig.sensing.cloud.preprocess`): workspace crop, RANSAC table plane (7.5 mm)
removed, statistical outlier removal (20 neighbours, std 1.5), normals (0.1 m, at most 30 neighbours) oriented
away from a point 5 cm below the object's bounding-box centre, random downsampling to ``n_points``. A cloud
with fewer points is filled up to ``n_points`` by drawing points again (as the dataset repository's loader
does, which samples with replacement); the points are stored in random order (ball queries take the first
points found in index order, as in PointNet++). Every random draw of a sample comes from a generator seeded by
(seed, object id, attempt), so a sample does not depend on the order of loading.

Labels: ``success`` (success-but-unstable counts as success) and ``stable`` (it counts as failure).

The samples are cached as one ``.npz`` per source, named by a digest of the source's files (names, sizes,
modification times), the number of points, the seed and :data:`CACHE_VERSION`; a rerun on an unchanged source
reads the cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rig.atomic import atomic_path
from rig.campaign.journal import mcap_path, read_campaign_config, read_journal, seed_campaigns
from rig.config import CloudConfig
from rig.episode.record import EpisodeRecord
from rig.errors import InputError
from rig.io.mcap_reader import read_episode, scan_streams
from rig.io.pcd import read_pcd
from rig.model.objects import catalog
from rig.sensing.cloud import preprocess

#: Bump when the preprocessing or the sample layout changes (old caches are then ignored).
CACHE_VERSION = 2

Progress = Callable[[str], None]


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Samples:
    """The study's samples, one row per grasp attempt.

    ``points`` / ``normals``: (M, N, 3) float32, the object cloud in ``base_link`` (m) and its unit normals;
    ``grasp_pos`` (M, 3) m and ``grasp_quat`` (M, 4) x y z w: the grasp frame in ``base_link`` (+x approach,
    z closing direction, origin 128 mm in front of the gripper base); ``success`` / ``stable`` (M,) bool;
    ``object_id`` / ``attempt`` (M,) int; ``n_distinct`` (M,) the cloud's points before filling up to N;
    ``object_names`` {id: name}; ``source`` (kind, path); ``dropped`` [(object_id, attempt, reason)].
    """

    points: np.ndarray
    normals: np.ndarray
    grasp_pos: np.ndarray
    grasp_quat: np.ndarray
    success: np.ndarray
    stable: np.ndarray
    object_id: np.ndarray
    attempt: np.ndarray
    n_distinct: np.ndarray
    object_names: dict[int, str]
    source: dict[str, Any]        # JSON values: kind, path, digest (and a run's campaign names)
    dropped: list[tuple[int, int, str]] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.points.shape[1])

    def label(self, name: str) -> np.ndarray:
        """The binary label ``success`` or ``stable`` as (M,) float32."""
        if name == "success":
            return self.success.astype(np.float32)
        if name == "stable":
            return self.stable.astype(np.float32)
        raise InputError(f"label {name!r}: expected success or stable")

    def object_name(self, oid: int) -> str:
        return self.object_names.get(int(oid), f"object {int(oid)}")

    # ----------------------------------------------------------------------------------------- cache
    def to_npz_dict(self) -> dict[str, np.ndarray]:
        meta = {"object_names": {str(k): v for k, v in self.object_names.items()}, "source": self.source,
                "dropped": [list(d) for d in self.dropped], "version": CACHE_VERSION}
        return {"points": self.points, "normals": self.normals, "grasp_pos": self.grasp_pos,
                "grasp_quat": self.grasp_quat, "success": self.success, "stable": self.stable,
                "object_id": self.object_id, "attempt": self.attempt, "n_distinct": self.n_distinct,
                "meta": np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)}

    @classmethod
    def from_npz(cls, z) -> Samples:
        meta = json.loads(bytes(z["meta"]).decode("utf-8"))
        if meta.get("version") != CACHE_VERSION:
            raise ValueError("cache version")
        return cls(points=z["points"], normals=z["normals"], grasp_pos=z["grasp_pos"], grasp_quat=z["grasp_quat"],
                   success=z["success"], stable=z["stable"], object_id=z["object_id"], attempt=z["attempt"],
                   n_distinct=z["n_distinct"],
                   object_names={int(k): v for k, v in meta["object_names"].items()}, source=meta["source"],
                   dropped=[(int(a), int(b), str(c)) for a, b, c in meta["dropped"]])


# --------------------------------------------------------------------------------------------------------
# Sources
# --------------------------------------------------------------------------------------------------------


def run_campaigns(directory: str | Path) -> list[Path]:
    """The campaigns of a run of several seeds (``RUN/seed_<seed>/``), in the order of their seeds; empty when
    ``directory`` is not such a run."""
    return [Path(directory) / name for name in seed_campaigns(Path(directory))]


def detect_source(directory: str | Path) -> tuple[str, Path]:
    """``("campaign", dir)``, ``("campaigns", run dir)`` or ``("real", grasp_ds root)``; InputError when the
    directory is none of them."""
    d = Path(directory)
    if not d.exists():
        raise InputError(f"{d}: no such directory")
    if not d.is_dir():
        raise InputError(f"{d}: not a directory")
    if (d / "config.toml").is_file() or (d / "episodes.jsonl").is_file():
        return "campaign", d
    if run_campaigns(d):
        return "campaigns", d
    for root in (d, d / "grasp_ds"):
        if (root / "json_files").is_dir():
            return "real", root
    raise InputError(f"{d}: neither a campaign (no config.toml), a run of campaigns (no seed_<n>/config.toml) nor "
                     f"the real dataset's layout (no json_files/ or grasp_ds/json_files/)")


def fixed_size(points: np.ndarray, normals: np.ndarray, n: int,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Exactly ``n`` points in random order: a random subset without replacement, or all points plus random
    repeats when there are fewer than ``n``."""
    m = points.shape[0]
    if m >= n:
        pick = rng.permutation(m)[:n]
    else:
        pick = rng.permutation(np.concatenate([np.arange(m), rng.integers(0, m, n - m)]))
    return points[pick], normals[pick]


def _unit_normals(normals: np.ndarray, points: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(normals, axis=1, keepdims=True)
    bad = ~np.isfinite(nrm[:, 0]) | (nrm[:, 0] < 1e-9)
    out = np.where(bad[:, None], 0.0, normals / np.where(bad, 1.0, nrm[:, 0])[:, None])
    if bad.any():   # a missing normal: away from the cloud's centre
        rel = points[bad] - points.mean(axis=0)
        out[bad] = rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-12)
    return out


def _sample_rng(seed: int, object_id: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(object_id) & 0xFFFFFFFF, int(attempt) & 0xFFFFFFFF])


def _canonical_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion x y z w with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _check_quat(q, where: str) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise InputError(f"{where}: grasp orientation {q.tolist()} is not 4 finite numbers")
    n = float(np.linalg.norm(q))
    if not 0.9 <= n <= 1.1:
        raise InputError(f"{where}: grasp orientation norm {n:.3f} is not ~1 (order x y z w)")
    return _canonical_quat(q)


class _Grasp(NamedTuple):
    """One sample's grasp, labels and identity: the grasp position (m) and quaternion (x y z w) in base_link,
    success and stable, the object id and attempt."""

    pos: Any
    quat: Any
    success: bool
    stable: bool
    object_id: int
    attempt: int


class _Builder:
    """Collects samples row by row."""

    def __init__(self, n_points: int):
        self.n = n_points
        self.rows: dict[str, list] = {k: [] for k in ("points", "normals", "grasp_pos", "grasp_quat", "success",
                                                       "stable", "object_id", "attempt", "n_distinct")}
        self.dropped: list[tuple[int, int, str]] = []

    def add(self, points, normals, g: _Grasp, rng: np.random.Generator) -> None:
        """One sample: the cloud (points, normals) resampled to ``n`` points, and its grasp."""
        points = np.asarray(points, np.float64)
        normals = _unit_normals(np.asarray(normals, np.float64), points)
        p, nr = fixed_size(points, normals, self.n, rng)
        for k, v in (("points", p.astype(np.float32)), ("normals", nr.astype(np.float32)),
                     ("grasp_pos", np.asarray(g.pos, np.float64)), ("grasp_quat", g.quat),
                     ("success", bool(g.success)), ("stable", bool(g.stable)), ("object_id", int(g.object_id)),
                     ("attempt", int(g.attempt)),
                     ("n_distinct", int(points.shape[0]))):
            self.rows[k].append(v)

    def build(self, object_names: dict[int, str], source: dict[str, str]) -> Samples:
        if not self.rows["points"]:
            why = f" ({len(self.dropped)} dropped: {self.dropped[0][2]}, ...)" if self.dropped else ""
            raise InputError(f"{source['path']}: no usable samples{why}")
        r = self.rows
        return Samples(points=np.stack(r["points"]), normals=np.stack(r["normals"]),
                       grasp_pos=np.stack(r["grasp_pos"]), grasp_quat=np.stack(r["grasp_quat"]),
                       success=np.array(r["success"], bool), stable=np.array(r["stable"], bool),
                       object_id=np.array(r["object_id"], np.int64), attempt=np.array(r["attempt"], np.int64),
                       n_distinct=np.array(r["n_distinct"], np.int64), object_names=object_names, source=source,
                       dropped=self.dropped)


def _progress_every(total: int) -> int:
    return max(1, min(100, math.ceil(total / 10)))


# --------------------------------------------------------------------------------------------------------
# A campaign
# --------------------------------------------------------------------------------------------------------


def episode_depth_cloud(path: Path) -> np.ndarray:
    """The world-frame cloud of an episode file's scan, as the robot computed it: the depth image back-projected
    with the depth camera's calibration from its record's ``camera_pose`` (the pose the robot believed), cropped
    to the file's workspace (:func:`rig.io.mcap_reader.scan_streams`). InputError naming the file when
    something is missing."""
    try:
        return scan_streams(read_episode(path, decode=False), path, frame_tree=False)["points"]
    except InputError as e:
        msg = str(e)
        raise InputError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"{path}: malformed scan ({type(e).__name__}: {e})") from None


def _campaign_digest(d: Path, records: list[EpisodeRecord], n_points: int, seed: int) -> str:
    h = hashlib.sha256(f"campaign v{CACHE_VERSION} n{n_points} s{seed}\n".encode())
    for name in ("config.toml", "episodes.jsonl"):
        p = d / name
        h.update(p.read_bytes() if p.exists() else b"-")
    for r in records:
        p = mcap_path(d, r.object, int(r.attempt))
        try:
            st = p.stat()
            h.update(f"{p.name} {st.st_size} {st.st_mtime_ns}\n".encode())
        except OSError:
            h.update(f"{r.object}/{r.attempt} missing\n".encode())
    return h.hexdigest()


def _load_campaign(d: Path, n_points: int, seed: int, progress: Progress) -> Samples:
    cfg, _ = read_campaign_config(d)
    cloud_cfg = dataclasses.replace(cfg.cloud, downsample_points=int(n_points))
    records = [r for r in read_journal(d) if r.invalid is None]
    if not records:
        raise InputError(f"{d}: the journal holds no valid episodes")
    b = _Builder(n_points)
    names: dict[int, str] = {}
    every = _progress_every(len(records))
    for i, r in enumerate(records):
        where = f"{d / 'episodes.jsonl'}: episode {r.episode_id}"
        try:
            oid, attempt = int(r.object_id), int(r.attempt)
            names[oid] = str(r.object)
            gp = r.grasp_pose
            if gp is None:
                raise InputError(f"{where}: labelled, but the record has no grasp_pose")
            pos = np.asarray(gp["position"], np.float64)
            if pos.shape != (3,) or not np.isfinite(pos).all():
                raise InputError(f"{where}: grasp position {gp['position']!r} is not 3 finite numbers")
            quat = _check_quat(gp["orientation"], where)
            success, stable = bool(r.success), bool(r.stable)
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{where}: malformed record ({type(e).__name__}: {e})") from None
        path = mcap_path(d, names[oid], attempt)
        if not path.is_file():
            raise InputError(f"{path}: missing (the journal lists episode {names[oid]}/{attempt:03d})")
        rng = _sample_rng(seed, oid, attempt)
        proc = preprocess(episode_depth_cloud(path), None, cloud_cfg, rng)
        if proc.empty:
            b.dropped.append((oid, attempt, "no object points after preprocessing"))
        else:
            b.add(proc.points, proc.normals, _Grasp(pos, quat, success, success and stable, oid, attempt), rng)
        if (i + 1) % every == 0 or i + 1 == len(records):
            progress(f"loading {d.name}: {i + 1}/{len(records)} episodes")
    return b.build(names, {"kind": "campaign", "path": str(d)})


# --------------------------------------------------------------------------------------------------------
# The real dataset's layout
# --------------------------------------------------------------------------------------------------------


def _real_entries(root: Path) -> list[tuple[int, str, Path]]:
    """(object id, attempt stem, JSON path) of every attempt under ``json_files/``, sorted."""
    jdir = root / "json_files"
    out = []
    for od in sorted(jdir.iterdir(), key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0,
                                                    p.name)):
        if od.name.startswith("."):
            continue
        if not od.is_dir() or not od.name.isdigit():
            raise InputError(f"{od}: unexpected entry in json_files/ (expected a folder named by object id)")
        for f in od.iterdir():
            if f.name.startswith("."):
                continue
            stem = f.name[:-5] if f.name.endswith(".json") else f.name
            if not f.is_file() or not stem.isdigit():
                raise InputError(f"{f}: unexpected file name (expected <attempt> or <attempt>.json)")
            out.append((int(od.name), stem, f))
    out.sort(key=lambda e: (e[0], int(e[1])))
    if not out:
        raise InputError(f"{jdir}: no attempts (expected json_files/<object_id>/<attempt>)")
    return out


def _cloud_paths(root: Path, oid: int, stem: str, json_name: str) -> list[Path]:
    """Candidate cloud files of an attempt, in order of preference: processed, then raw."""
    out = []
    for sub in ("point_clouds_processed", "point_clouds"):
        for name in dict.fromkeys((f"{stem}.pcd", f"{json_name}.pcd")):
            out.append(root / sub / str(oid) / name)
    return out


def _real_digest(root: Path, entries, n_points: int, seed: int) -> str:
    h = hashlib.sha256(f"real v{CACHE_VERSION} n{n_points} s{seed}\n".encode())
    for oid, stem, f in entries:
        for p in [f] + _cloud_paths(root, oid, stem, f.name):
            try:
                st = p.stat()
                h.update(f"{p.relative_to(root)} {st.st_size} {st.st_mtime_ns}\n".encode())
            except OSError:
                pass
    return h.hexdigest()


def _pose_from_stamped(doc: dict, key: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        ps = doc[key]
        pose = ps["pose"] if "pose" in ps else ps
        p, o = pose["position"], pose["orientation"]
        pos = np.array([float(p["x"]), float(p["y"]), float(p["z"])])
        quat = np.array([float(o["x"]), float(o["y"]), float(o["z"]), float(o["w"])])
    except KeyError as e:
        raise InputError(f"{where}: {key} has no {e} (expected a geometry_msgs/PoseStamped)") from None
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key} is not a geometry_msgs/PoseStamped of numbers") from None
    if not np.isfinite(pos).all():
        raise InputError(f"{where}: {key} position is not finite")
    return pos, _check_quat(quat, f"{where}: {key}")


def _flag(doc: dict, key: str, where: str) -> bool:
    if key not in doc:
        raise InputError(f"{where}: no key {key!r}")
    v = doc[key]
    if isinstance(v, bool) or (isinstance(v, (int, float)) and v in (0, 1)):
        return bool(v)
    raise InputError(f"{where}: {key} = {v!r}, expected 0 or 1")


def read_real_attempt(f: Path) -> dict:
    """One attempt's JSON document: ``object_id``, ``grasp_pos``, ``grasp_quat``, ``success``, ``stable``."""
    try:
        doc = json.loads(f.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"{f}: cannot read ({e.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{f}: not valid JSON ({e})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{f}: expected a JSON object")
    try:
        oid = int(doc["object_id"])
    except KeyError:
        raise InputError(f"{f}: no key 'object_id'") from None
    except (TypeError, ValueError):
        raise InputError(f"{f}: object_id {doc['object_id']!r} is not an integer") from None
    pos, quat = _pose_from_stamped(doc, "grasp_pose", str(f))
    success, stable = _flag(doc, "success", str(f)), _flag(doc, "stable_success", str(f))
    # the repository's loader: stable_success = 1 is a success whatever ``success`` says
    return {"object_id": oid, "grasp_pos": pos, "grasp_quat": quat, "success": success or stable,
            "stable": stable}


def _load_real(root: Path, n_points: int, seed: int, progress: Progress) -> Samples:
    cloud_cfg = dataclasses.replace(CloudConfig(), downsample_points=int(n_points))
    entries = _real_entries(root)
    try:
        names = {int(r["id"]): str(r["name"]) for r in catalog()}
    except Exception:   # the names are cosmetic
        names = {}
    b = _Builder(n_points)
    every = _progress_every(len(entries))
    for i, (oid_dir, stem, f) in enumerate(entries):
        doc = read_real_attempt(f)
        if doc["object_id"] != oid_dir:
            raise InputError(f"{f}: object_id {doc['object_id']} but the file is in json_files/{oid_dir}/")
        attempt = int(stem)
        cands = _cloud_paths(root, oid_dir, stem, f.name)
        path = next((p for p in cands if p.is_file()), None)
        if path is None:
            raise InputError(f"{root / 'point_clouds' / str(oid_dir) / (stem + '.pcd')}: missing "
                             f"(no point cloud for {f})")
        rng = _sample_rng(seed, oid_dir, attempt)
        pcd = read_pcd(path)
        if path.parent.parent.name == "point_clouds_processed":
            if pcd.normals is None:
                raise InputError(f"{path}: a processed cloud without normals (expected normal_x/y/z)")
            ok = np.isfinite(pcd.points).all(axis=1) & np.isfinite(pcd.normals).all(axis=1)
            pts, nrm = pcd.points[ok], pcd.normals[ok]
        else:
            proc = preprocess(pcd.points, None, cloud_cfg, rng)
            pts, nrm = proc.points, proc.normals
        if pts.shape[0] == 0:
            b.dropped.append((oid_dir, attempt, f"no object points in {path.name}"))
        else:
            b.add(pts, nrm, _Grasp(doc["grasp_pos"], doc["grasp_quat"], doc["success"], doc["stable"], oid_dir,
                                   attempt), rng)
        if (i + 1) % every == 0 or i + 1 == len(entries):
            progress(f"loading {root.name}: {i + 1}/{len(entries)} attempts")
    used = {int(o) for o in b.rows["object_id"]}
    return b.build({o: names.get(o, f"object {o}") for o in sorted(used)}, {"kind": "real", "path": str(root)})


# --------------------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------------------


def load_samples(directory: str | Path, n_points: int = 1024, seed: int = 0, cache_dir: str | Path | None = None,
                 progress: Progress | None = _stderr) -> Samples:
    """The samples of a campaign or of a directory in the real dataset's layout (module docstring).

    With ``cache_dir`` the samples are read from / written to ``cache_dir/samples-<kind>-<digest>.npz``.
    """
    progress = progress or (lambda _msg: None)
    if int(n_points) < 16:
        raise InputError(f"--points {n_points}: at least 16")
    kind, root = detect_source(directory)
    if kind == "campaigns":
        subs = run_campaigns(root)
        return pool_samples([load_samples(sub, n_points, seed, cache_dir, progress) for sub in subs], subs, root)
    if kind == "campaign":
        read_campaign_config(root)
        records = [r for r in read_journal(root) if r.invalid is None]
        digest = _campaign_digest(root, records, n_points, seed)
    else:
        digest = _real_digest(root, _real_entries(root), n_points, seed)
    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / f"samples-{kind}-{digest[:20]}.npz"
        if cache.is_file():
            try:
                with np.load(cache, allow_pickle=False) as z:
                    s = Samples.from_npz(z)
                progress(f"loading {root.name}: {len(s)} samples from the cache {cache.name}")
                return s
            except Exception:   # a stale or damaged cache is rebuilt
                pass
    s = _load_campaign(root, n_points, seed, progress) if kind == "campaign" else _load_real(root, n_points, seed,
                                                                                            progress)
    s.source["digest"] = digest
    if cache is not None:
        try:
            cache.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(cache) as tmp:
                with open(tmp, "wb") as fh:
                    # numeric arrays only (no pickling); allow_pickle named, the stub types the arrays as **kwds
                    np.savez(fh, allow_pickle=False, **s.to_npz_dict())
        except OSError as e:
            raise InputError(f"{cache}: cannot write the sample cache ({e.strerror})") from None
    return s


def pool_samples(parts: list[Samples], dirs: list[Path], root: Path) -> Samples:
    """The samples of a run's campaigns (``parts``, from the directories ``dirs``, in the order of their seeds) as
    one set. InputError when two campaigns give one object id different names (not the same object set)."""
    names: dict[int, str] = {}
    for part, d in zip(parts, dirs):
        for oid, name in part.object_names.items():
            if names.setdefault(oid, name) != name:
                raise InputError(f"{root}: object id {oid} is {names[oid]!r} in one campaign and {name!r} in {d}")
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in
           ("points", "normals", "grasp_pos", "grasp_quat", "success", "stable", "object_id", "attempt",
            "n_distinct")}
    digest = hashlib.sha256(" ".join(p.source.get("digest", "") for p in parts).encode()).hexdigest()
    source = {"kind": "campaigns", "path": str(root), "campaigns": [d.name for d in dirs],
              "digest": digest}
    return Samples(**cat, object_names=dict(sorted(names.items())), source=source,
                   dropped=[d for p in parts for d in p.dropped])


def check_sources(source: Any, train: Any, test: Any) -> None:
    """Refuse (InputError) a study given both DIR and --train/--test, neither, or only one of --train/--test."""
    if source is not None and (train is not None or test is not None):
        raise InputError("give either DIR (cross-validation) or --train DIR --test DIR, not both")
    if source is None and train is None and test is None:
        raise InputError("no data: give DIR (cross-validation) or --train DIR --test DIR")
    if source is None and (train is None or test is None):
        raise InputError("--train and --test go together")


def count_attempts(directory: str | Path) -> int:
    """The number of attempts a source offers before loading (valid journal records, or JSON documents)."""
    kind, root = detect_source(directory)
    if kind == "campaigns":
        return sum(count_attempts(sub) for sub in run_campaigns(root))
    if kind == "campaign":
        read_campaign_config(root)
        return sum(1 for r in read_journal(root) if r.invalid is None)
    return len(_real_entries(root))


def describe(s: Samples) -> dict[str, Any]:
    """Counts for the report: samples, objects, label rates, dropped samples."""
    return {"samples": len(s), "objects": len(set(s.object_id.tolist())),
            "success_rate": float(s.success.mean()), "stable_rate": float(s.stable.mean()),
            "dropped": len(s.dropped), "source": dict(s.source),
            "median_distinct_points": float(np.median(s.n_distinct))}

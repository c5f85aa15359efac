"""Folds, training and evaluation of the grasp-success study, and the study driver (needs torch).

Training follows the paper (Toskov and Cosgun; the dataset repository's trainer): Adam, learning rate 0.001,
weight decay 1e-4, the learning rate multiplied by 0.7 every 20 of 200 epochs, batches of 32, binary
cross-entropy on one logit. With fewer epochs the schedule is compressed in proportion (the rate is still
multiplied by 0.7 every tenth of the run), so a short run ends at the same learning rate as the paper's.

Folds (:func:`make_folds`): k-fold cross-validation, seeded, stratified by object and outcome (failure,
success but unstable, stable success), so every fold holds about 1/k of each object's attempts of each kind
and both labels use the same folds (paired comparisons). The dataset repository split a seeded permutation
into contiguous folds; stratifying only removes the fold-to-fold drift in object mix and label rate.

Accuracy per fold is measured on the fold's held-out attempts with the model after the last epoch
("final"). The dataset repository kept the best test accuracy over the epochs ("best epoch"), which selects the
model on the test fold and is optimistic; both are reported, the paper's figures are of the second kind.
"""

from __future__ import annotations

import hashlib
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rig.atomic import atomic_path, make_dirs
from rig.dataset import GraspDataset
from rig.errors import InputError
from rig.study import LABELS, REPRESENTATIONS
from rig.study.data import Samples, check_sources, describe, detect_source
from rig.study.pointnet2 import WIDTHS, NetSpec, PointNet2SSG, count_parameters, precompute_groups
from rig.study.representations import build_inputs, input_channels
from rig.workers import worker_start_method

PAPER_EPOCHS = 200
PAPER_LR_STEP = 20
LR_GAMMA = 0.7
LEARNING_RATE = 1e-3
WEIGHT_DECAY = 1e-4
BATCH_SIZE = 32
GROUPS_VERSION = 1


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def select_device(name: str = "auto") -> torch.device:
    """``auto``: CUDA when present, else Apple's MPS, else the CPU; ``cuda`` / ``mps`` / ``cpu`` as asked."""
    mps = getattr(torch.backends, "mps", None)
    has_mps = bool(mps is not None and mps.is_available())
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "mps" if has_mps else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device cuda: no CUDA device is available to torch {torch.__version__}")
    if name == "mps" and not has_mps:
        raise InputError("--device mps: no MPS device is available")
    if name not in ("cpu", "cuda", "mps"):
        raise InputError(f"--device {name!r}: expected auto, cpu, cuda or mps")
    return torch.device(name)


def lr_step_for(epochs: int) -> int:
    """Epochs between learning-rate decays: the paper's 20 of 200, in proportion."""
    return max(1, round(PAPER_LR_STEP * epochs / PAPER_EPOCHS))


def make_folds(s: Samples, k: int, seed: int) -> np.ndarray:
    """(M,) fold index 0..k-1 of every sample, stratified by (object, outcome) (module docstring)."""
    m = len(s)
    if k < 2:
        raise InputError(f"--folds {k}: at least 2")
    if k > m:
        raise InputError(f"--folds {k}: more folds than the {m} samples")
    outcome = s.success.astype(int) + s.stable.astype(int)
    rng = np.random.default_rng([int(seed), 7919])
    fold = np.empty(m, np.int64)
    offset = 0
    # groups in the order (outcome, object), the round-robin carried from group to group: each group is split
    # to within one sample, and so is each outcome class as a whole
    for out_k, oid in sorted(set(zip(outcome.tolist(), s.object_id.tolist()))):
        idx = np.flatnonzero((s.object_id == oid) & (outcome == out_k))
        idx = idx[rng.permutation(idx.size)]
        fold[idx] = (offset + np.arange(idx.size)) % k
        offset += idx.size
    return fold


# --------------------------------------------------------------------------------------------------------
# Inputs of one representation, with their sampling and grouping indices
# --------------------------------------------------------------------------------------------------------


@dataclass
class Inputs:
    """A representation's arrays for every sample, ready to batch."""

    rep: str
    xyz: np.ndarray
    feats: np.ndarray
    pose: np.ndarray | None
    groups: dict[str, np.ndarray]
    seconds: float = 0.0

    def batch(self, idx: np.ndarray, device: torch.device) -> tuple:
        def t(a):
            return torch.from_numpy(np.ascontiguousarray(a[idx])).to(device)
        pose = None if self.pose is None else t(self.pose)
        return (t(self.xyz), t(self.feats), t(self.groups["c1"]), t(self.groups["g1"]), t(self.groups["c2"]),
                t(self.groups["g2"]), pose)


def prepare_inputs(rep: str, s: Samples, spec: NetSpec, cache_dir: Path | None = None, seed: int = 0,
                   progress: Callable[[str], None] = _stderr) -> Inputs:
    """Build representation ``rep`` of ``s`` and its sampling/grouping indices (cached beside the samples)."""
    t0 = time.perf_counter()
    xyz, feats, pose = build_inputs(rep, s, gripper_points=s.n_points, gripper_seed=seed)
    groups = None
    cache = None
    digest = s.source.get("digest")
    if cache_dir is not None and digest:
        key = hashlib.sha256(repr((GROUPS_VERSION, digest, rep, spec.geometry(), seed, xyz.shape)).encode())
        cache = Path(cache_dir) / f"groups-{rep}-{key.hexdigest()[:20]}.npz"
        if cache.is_file():
            try:
                with np.load(cache, allow_pickle=False) as z:
                    groups = {k: z[k] for k in ("c1", "g1", "c2", "g2")}
                if groups["c1"].shape[0] != xyz.shape[0]:
                    groups = None
            except Exception:
                groups = None
    if groups is None:
        progress(f"[{rep}] sampling and grouping {xyz.shape[0]} clouds of {xyz.shape[1]} points")
        groups = {}
        chunk = 128
        parts: list[dict[str, np.ndarray]] = []
        for a in range(0, xyz.shape[0], chunk):
            parts.append(precompute_groups(xyz[a:a + chunk], spec))
        groups = {k: np.concatenate([p[k] for p in parts]) for k in ("c1", "g1", "c2", "g2")}
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(cache) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, **groups)
    return Inputs(rep=rep, xyz=xyz, feats=feats, pose=pose, groups=groups, seconds=time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------------------
# One training run
# --------------------------------------------------------------------------------------------------------


@dataclass
class RunResult:
    """One model trained on ``train`` and tested on ``test`` for every epoch."""

    train_loss: list[float] = field(default_factory=list)
    train_acc: list[float] = field(default_factory=list)
    test_acc: list[float] = field(default_factory=list)
    test_loss: list[float] = field(default_factory=list)
    epoch_seconds: list[float] = field(default_factory=list)
    test_prob: np.ndarray | None = None          # after the last epoch
    majority_acc: float = 0.0
    n_train: int = 0
    n_test: int = 0
    parameters: int = 0

    @property
    def final_acc(self) -> float:
        return self.test_acc[-1]

    @property
    def best_acc(self) -> float:
        return max(self.test_acc)

    @property
    def best_epoch(self) -> int:
        return int(np.argmax(self.test_acc)) + 1


def _evaluate(model, inp: Inputs, idx: np.ndarray, y: np.ndarray, device, batch: int) -> tuple[np.ndarray, float]:
    model.eval()
    probs = []
    loss = 0.0
    with torch.no_grad():
        for a in range(0, idx.size, batch):
            b = idx[a:a + batch]
            logit = model(*inp.batch(b, device))
            target = torch.from_numpy(y[b]).to(device)
            loss += float(torch.nn.functional.binary_cross_entropy_with_logits(logit, target, reduction="sum"))
            probs.append(torch.sigmoid(logit).cpu().numpy())
    return np.concatenate(probs) if probs else np.zeros(0), loss / max(1, idx.size)


def object_majority_accuracy(train_obj: np.ndarray, train_y: np.ndarray, test_obj: np.ndarray,
                             test_y: np.ndarray) -> float:
    """Accuracy of predicting, for every test attempt, the more frequent training label of its object (the
    overall one for an object not seen in training): what knowing the object alone is worth."""
    if test_y.size == 0:
        return float("nan")
    overall = 1.0 if train_y.mean() >= 0.5 else 0.0
    pred = np.full(test_y.size, overall)
    for oid in np.unique(test_obj):
        m = train_obj == oid
        if m.any():
            pred[test_obj == oid] = 1.0 if train_y[m].mean() >= 0.5 else 0.0
    return float((pred == test_y).mean())


@dataclass(frozen=True)
class Split:
    """The samples of a training or test set: the network's ``inputs``, the labels ``y`` (0/1 per sample) and
    the indices ``idx`` of the samples in the set."""

    inputs: Inputs
    y: np.ndarray
    idx: np.ndarray


@dataclass(frozen=True)
class TrainSettings:
    """How one network is trained: its ``net`` spec, ``epochs``, the ``seed`` of its weights and batches, the
    torch ``device`` and the batch size."""

    net: NetSpec
    epochs: int
    seed: int
    device: torch.device
    batch_size: int = BATCH_SIZE


def train_run(train: Split, test: Split, settings: TrainSettings,
              on_epoch: Callable[[int, RunResult], None] | None = None) -> RunResult:
    """Train a fresh network on ``train.inputs[train.idx]`` for ``settings.epochs`` epochs, testing on
    ``test.inputs[test.idx]`` after each epoch."""
    inp, y, train_idx = train.inputs, train.y, train.idx
    test_ins, test_y, test_idx = test.inputs, test.y, test.idx
    spec, epochs, seed, device = settings.net, settings.epochs, settings.seed, settings.device
    batch_size = settings.batch_size
    torch.manual_seed(int(seed))
    rng = np.random.default_rng(int(seed))
    c_feat, pose_dim = input_channels(inp.rep)
    model = PointNet2SSG(c_feat, pose_dim, spec).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE, betas=(0.9, 0.999), eps=1e-8,
                           weight_decay=WEIGHT_DECAY)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=lr_step_for(epochs), gamma=LR_GAMMA)
    res = RunResult(n_train=int(train_idx.size), n_test=int(test_idx.size), parameters=count_parameters(model))
    majority = 1.0 if y[train_idx].mean() >= 0.5 else 0.0
    res.majority_acc = float((test_y[test_idx] == majority).mean()) if test_idx.size else float("nan")
    for epoch in range(1, epochs + 1):
        t0 = time.perf_counter()
        model.train()
        order = train_idx[rng.permutation(train_idx.size)]
        batches = [order[a:a + batch_size] for a in range(0, order.size, batch_size)]
        if len(batches) > 1 and batches[-1].size < 2:   # batch norm needs two samples
            batches[-2] = np.concatenate([batches[-2], batches.pop()])
        total, correct, n = 0.0, 0, 0
        for b in batches:
            if b.size < 2:
                continue
            target = torch.from_numpy(y[b]).to(device)
            logit = model(*inp.batch(b, device))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * b.size
            correct += int(((logit.detach() > 0).float() == target).sum())
            n += b.size
        sched.step()
        prob, test_loss = _evaluate(model, test_ins, test_idx, test_y, device, max(batch_size, 64))
        res.train_loss.append(total / max(1, n))
        res.train_acc.append(correct / max(1, n))
        res.test_acc.append(float(((prob > 0.5) == (test_y[test_idx] > 0.5)).mean()) if test_idx.size else float("nan"))
        res.test_loss.append(test_loss)
        res.epoch_seconds.append(time.perf_counter() - t0)
        res.test_prob = prob
        if on_epoch is not None:
            on_epoch(epoch, res)
    return res


# --------------------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudySpec:
    """What to run (the command line's arguments, validated)."""

    out: Path
    source: Path | None = None          # cross-validation on one directory
    train: Path | None = None           # or train on one, test on another
    test: Path | None = None
    epochs: int = PAPER_EPOCHS
    folds: int = 5
    representations: tuple[str, ...] = REPRESENTATIONS
    labels: tuple[str, ...] = LABELS
    points: int = 1024
    width: str = "full"
    seed: int = 0
    device: str = "auto"
    batch_size: int = BATCH_SIZE
    threads: int = 0
    jobs: int = 1

    @property
    def mode(self) -> str:
        return "cv" if self.source is not None else "train_test"

    def validate(self) -> StudySpec:
        """This spec if every argument is in range, else InputError naming the option."""
        check_sources(self.source, self.train, self.test)
        if self.epochs < 1:
            raise InputError(f"--epochs {self.epochs}: at least 1")
        if self.mode == "cv" and self.folds < 2:
            raise InputError(f"--folds {self.folds}: at least 2")
        self._check_models()
        self._check_resources()
        return self

    def _check_models(self) -> None:
        """The representations, labels, network width and point count."""
        if not self.representations:
            raise InputError("--representations: none given")
        for r in self.representations:
            if r not in REPRESENTATIONS:
                raise InputError(f"--representations {r!r}: expected {', '.join(REPRESENTATIONS)} or all")
        for lab in self.labels:
            if lab not in LABELS:
                raise InputError(f"--labels {lab!r}: expected {', '.join(LABELS)}")
        if not self.labels:
            raise InputError("--labels: none given")
        if self.width not in WIDTHS:
            raise InputError(f"--width {self.width!r}: expected {' or '.join(WIDTHS)}")
        spec = WIDTHS[self.width]
        if self.points < spec.npoint1:
            raise InputError(f"--points {self.points}: the {self.width} network samples {spec.npoint1} centroids, "
                             f"give at least that many points")
        if self.points > 100_000:
            raise InputError(f"--points {self.points}: at most 100000")

    def _check_resources(self) -> None:
        """The batch size, threads, parallel jobs and device."""
        if self.batch_size < 2:
            raise InputError(f"--batch-size {self.batch_size}: at least 2 (batch norm)")
        if self.threads < 0:
            raise InputError(f"--threads {self.threads}: not negative")
        if self.jobs < 1:
            raise InputError(f"--jobs {self.jobs}: at least 1")
        if self.jobs > 1:
            import multiprocessing as mp
            if "fork" not in mp.get_all_start_methods():
                raise InputError(f"--jobs {self.jobs}: parallel runs need fork(), not available here; use --jobs 1")
            if self.device not in ("auto", "cpu"):
                raise InputError(f"--jobs {self.jobs}: parallel runs are for the CPU; with --device "
                                 f"{self.device} use --jobs 1")


@dataclass
class _Job:
    """Everything one representation's training runs need (shared with forked workers)."""

    rep: str
    inp: Inputs
    tin: Inputs
    train_s: Samples
    test_s: Samples
    splits: list
    spec: StudySpec
    net: NetSpec
    device: torch.device
    progress: Callable[[str], None]


_CURRENT_JOB: _Job | None = None      # set before forking workers (they inherit it), or sent to spawned ones
_PARENT_PID: int | None = None        # in a worker: the study's process


def _run_task(job: _Job, label: str, f: int) -> tuple[tuple[str, int], tuple[dict[str, Any], np.ndarray | None]]:
    """One model: representation ``job.rep``, ``label``, fold ``f``; (key, (fold record, test probabilities))."""
    spec = job.spec
    tr, te = job.splits[f]
    tag = f"[{job.rep} / {label}]" + (f" fold {f + 1}/{len(job.splits)}" if spec.mode == "cv" else "")

    def on_epoch(epoch: int, r: RunResult) -> None:
        if _PARENT_PID is not None and os.getppid() != _PARENT_PID:
            os._exit(1)                     # a worker whose study was killed stops at the next epoch
        job.progress(f"{tag} epoch {epoch}/{spec.epochs}: loss {r.train_loss[-1]:.3f}, "
                     f"train acc {100 * r.train_acc[-1]:.1f}%, test acc {100 * r.test_acc[-1]:.1f}% "
                     f"({r.epoch_seconds[-1]:.1f} s)")

    r = train_run(Split(job.inp, job.train_s.label(label), tr), Split(job.tin, job.test_s.label(label), te),
                  TrainSettings(job.net, spec.epochs, seed=_run_seed(spec.seed, job.rep, label, f), device=job.device,
                                batch_size=spec.batch_size), on_epoch=on_epoch)
    job.progress(f"{tag} done: test acc {100 * r.final_acc:.1f}% after the last epoch, "
                 f"{100 * r.best_acc:.1f}% at best (epoch {r.best_epoch}), "
                 f"majority class {100 * r.majority_acc:.1f}%")
    obj_major = object_majority_accuracy(job.train_s.object_id[tr], job.train_s.label(label)[tr],
                                         job.test_s.object_id[te], job.test_s.label(label)[te])
    fold_out: dict[str, Any] = {"fold": f, "n_train": r.n_train, "n_test": r.n_test, "final_acc": r.final_acc,
                "best_acc": r.best_acc, "best_epoch": r.best_epoch, "majority_acc": r.majority_acc,
                "object_majority_acc": obj_major,
                "parameters": r.parameters,
                "curve": {"train_loss": r.train_loss, "train_acc": r.train_acc, "test_acc": r.test_acc,
                          "test_loss": r.test_loss},
                "epoch_s": r.epoch_seconds}
    return (label, f), (fold_out, r.test_prob)


def _worker_init(threads: int, parent: int, job: _Job | None = None) -> None:
    """A training worker's start: the study's pid, its torch threads and (spawned) the job it was sent.

    A worker dies at the pool's SIGTERM (the default: a forked one does not keep the command's stop handlers,
    :func:`rig.signals.stop_on_signals`) and leaves Ctrl-C to the study's process, which ends the pool."""
    global _PARENT_PID, _CURRENT_JOB
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PARENT_PID = parent
    if job is not None:
        _CURRENT_JOB = job
    torch.set_num_threads(max(1, threads))


def _worker(task: tuple[str, int]):
    assert _CURRENT_JOB is not None
    return _run_task(_CURRENT_JOB, *task)


def _run_tasks(job: _Job, tasks: list[tuple[str, int]], jobs: int):
    """The training runs of one representation, one after the other or ``jobs`` at a time in worker processes:
    forked where that is safe (:func:`rig.workers.worker_start_method`: the inputs are inherited, not
    copied), else spawned and sent the job once each (a process with threads of its own, such as Ray's or a
    renderer's, cannot be forked safely)."""
    global _CURRENT_JOB
    if jobs <= 1 or len(tasks) <= 1:
        return [_run_task(job, *t) for t in tasks]
    import multiprocessing as mp

    ctx = mp.get_context(worker_start_method())
    sent = None if ctx.get_start_method() == "fork" else replace(job, progress=_stderr)
    _CURRENT_JOB = job
    try:
        with ctx.Pool(min(jobs, len(tasks)), initializer=_worker_init,
                      initargs=(torch.get_num_threads(), os.getpid(), sent)) as pool:
            return list(pool.imap_unordered(_worker, tasks))
    finally:
        _CURRENT_JOB = None


def _run_seed(seed: int, rep: str, label: str, fold: int) -> int:
    """A training run's own seed, from the study's seed and what the run is."""
    key = [int(seed), REPRESENTATIONS.index(rep), LABELS.index(label), int(fold)]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def _prepare_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    make_dirs(out / "cache", "--out")
    if not os.access(out, os.W_OK):
        raise InputError(f"--out {out}: not writable")


def run_study(spec: StudySpec, progress: Callable[[str], None] = _stderr) -> dict[str, Any]:
    """Run the study and return its results (the content of ``results.json``); the caller writes the report."""
    spec.validate()
    device = select_device("cpu" if spec.jobs > 1 else spec.device)
    if spec.threads:
        torch.set_num_threads(spec.threads)
    elif spec.jobs > 1:
        torch.set_num_threads(1)            # one thread per worker unless asked otherwise
    for d in (spec.source, spec.train, spec.test):
        if d is not None:
            detect_source(d)
    _prepare_out(spec.out)
    cache = spec.out / "cache"
    net = WIDTHS[spec.width]
    t_start = time.perf_counter()
    timing: dict[str, Any] = {"load_s": 0.0, "prepare_s": {}, "train_s": {}, "epoch_s": {}}

    t0 = time.perf_counter()
    if spec.source is not None:                     # cross-validation (spec.mode "cv")
        train_s = GraspDataset(spec.source, spec.points, spec.seed, cache, progress=progress).samples
        test_s = train_s
        fold = make_folds(train_s, spec.folds, spec.seed)
        splits = [(np.flatnonzero(fold != f), np.flatnonzero(fold == f)) for f in range(spec.folds)]
    else:
        assert spec.train is not None and spec.test is not None      # StudySpec.validate: check_sources
        train_s = GraspDataset(spec.train, spec.points, spec.seed, cache, progress=progress).samples
        test_s = GraspDataset(spec.test, spec.points, spec.seed, cache, progress=progress).samples
        fold = None
        splits = [(np.arange(len(train_s)), np.arange(len(test_s)))]
    timing["load_s"] = time.perf_counter() - t0
    progress(f"study on {device}: {len(train_s)} samples" + ("" if spec.mode == "cv" else f" -> {len(test_s)}")
             + f", {spec.width} network, {spec.epochs} epochs, "
             + (f"{spec.folds} folds" if spec.mode == "cv" else "train/test")
             + f", torch threads {torch.get_num_threads()}" + (f" x {spec.jobs} jobs" if spec.jobs > 1 else ""))

    runs: dict[str, dict[str, Any]] = {}
    for rep in spec.representations:
        inp = prepare_inputs(rep, train_s, net, cache, spec.seed, progress)
        tin = inp if test_s is train_s else prepare_inputs(rep, test_s, net, cache, spec.seed, progress)
        timing["prepare_s"][rep] = inp.seconds + (0.0 if tin is inp else tin.seconds)
        job = _Job(rep=rep, inp=inp, tin=tin, train_s=train_s, test_s=test_s, splits=splits, spec=spec, net=net,
                   device=device, progress=progress)
        tasks = [(label, f) for label in spec.labels for f in range(len(splits))]
        t_rep = time.perf_counter()
        done = dict(_run_tasks(job, tasks, spec.jobs))
        timing["train_s"][rep] = time.perf_counter() - t_rep
        runs[rep] = {}
        for label in spec.labels:
            probs = np.full(len(test_s), np.nan)
            folds_out = []
            for f, (_, te) in enumerate(splits):
                fold_out, prob = done[(label, f)]
                probs[te] = prob
                folds_out.append(fold_out)
            runs[rep][label] = summarize_runs(folds_out, probs, test_s.label(label), test_s)
            timing["epoch_s"][f"{rep}/{label}"] = float(np.median([s for fo in folds_out for s in fo["epoch_s"]]))
    timing["total_s"] = time.perf_counter() - t_start

    return {
        "mode": spec.mode,
        "source": None if spec.source is None else str(spec.source),
        "train": None if spec.train is None else str(spec.train),
        "test": None if spec.test is None else str(spec.test),
        "settings": {"epochs": spec.epochs, "folds": spec.folds if spec.mode == "cv" else None,
                     "points": spec.points, "width": spec.width, "network": net.as_dict(), "seed": spec.seed,
                     "device": str(device), "batch_size": spec.batch_size, "learning_rate": LEARNING_RATE,
                     "weight_decay": WEIGHT_DECAY, "lr_step_epochs": lr_step_for(spec.epochs),
                     "lr_gamma": LR_GAMMA, "torch": torch.__version__, "threads": torch.get_num_threads(),
                     "jobs": spec.jobs,
                     "representations": list(spec.representations), "labels": list(spec.labels)},
        "data": {"train": describe(train_s), "test": describe(test_s)} if test_s is not train_s
        else {"train": describe(train_s)},
        "dropped": [list(d) for d in train_s.dropped]
        + ([] if test_s is train_s else [list(d) for d in test_s.dropped]),
        "object_names": {str(k): v for k, v in sorted(test_s.object_names.items())},
        "fold_of_sample": None if fold is None else fold.tolist(),
        "runs": runs,
        "timing": timing,
    }


def summarize_runs(folds_out: list[dict], probs: np.ndarray, y: np.ndarray, s: Samples) -> dict[str, Any]:
    """Mean and spread over folds, and per-object accuracy of the last-epoch predictions (pooled: every
    held-out attempt counted once)."""
    final = np.array([f["final_acc"] for f in folds_out])
    best = np.array([f["best_acc"] for f in folds_out])
    maj = np.array([f["majority_acc"] for f in folds_out])
    omaj = np.array([f.get("object_majority_acc", np.nan) for f in folds_out])
    tested = np.isfinite(probs)
    correct = (probs > 0.5) == (y > 0.5)
    per_object = {}
    for oid in sorted(set(s.object_id[tested].tolist())):
        m = tested & (s.object_id == oid)
        per_object[str(oid)] = {"n": int(m.sum()), "correct": int(correct[m].sum()),
                                "acc": float(correct[m].mean()), "positive_rate": float(y[m].mean())}
    return {"folds": folds_out,
            "final_mean": float(final.mean()), "final_std": float(final.std()),
            "best_mean": float(best.mean()), "best_std": float(best.std()),
            "majority_mean": float(maj.mean()), "majority_std": float(maj.std()),
            "object_majority_mean": float(omaj.mean()), "object_majority_std": float(omaj.std()),
            "pooled_acc": float(correct[tested].mean()) if tested.any() else math.nan,
            "per_object": per_object}

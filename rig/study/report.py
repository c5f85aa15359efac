"""The study's report: ``report.md`` (overall and per-object accuracy tables), ``results.json`` (everything,
with every fold's learning curve) and two plots: ``accuracy.png`` (test accuracy against the epoch, mean and
spread over the folds, one line per representation, one panel per label, as in the paper's figure) and
``per_object.png`` (the per-object accuracy of each representation).

Every file is written atomically after the training has finished (``rig.atomic``), so a report on disk is
always whole.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rig.atomic import atomic_write
from rig.study import LABEL_TITLES, PAPER_ACCURACY, REPRESENTATION_TITLES

#: The paper's ranking: gripper as a point cloud > cloud in the grasp frame > appended pose.
PAPER_RANKING = ("gripper", "grasp_frame", "pose")


def _pct(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f}"


def _pm(mean: float, std: float, cv: bool) -> str:
    return f"{_pct(mean)} ± {_pct(std)}" if cv else _pct(mean)


def ranking(res: dict[str, Any], label: str, key: str = "final_mean") -> list[str]:
    """The representations of ``label`` ordered by accuracy, best first."""
    reps = [r for r in res["runs"] if label in res["runs"][r]]
    return sorted(reps, key=lambda r: -res["runs"][r][label][key])


def ranking_matches_paper(res: dict[str, Any], label: str, key: str = "final_mean") -> bool | None:
    """Whether the measured order agrees with the paper's on the representations that were run (None with
    fewer than two)."""
    got = ranking(res, label, key)
    if len(got) < 2:
        return None
    return got == [r for r in PAPER_RANKING if r in got]


def paired_difference(res: dict[str, Any], label: str, a: str, b: str, key: str = "final_acc") -> np.ndarray:
    """Per-fold accuracy of representation ``a`` minus ``b`` (the folds are shared)."""
    fa = [f[key] for f in res["runs"][a][label]["folds"]]
    fb = [f[key] for f in res["runs"][b][label]["folds"]]
    return np.asarray(fa) - np.asarray(fb)


KIND_TITLES = {"campaign": "a campaign", "campaigns": "a run of campaigns", "real": "the real dataset's layout"}


def _source_line(res: dict[str, Any]) -> str:
    def kind(part: str) -> str:
        k = res["data"][part]["source"]["kind"]
        return KIND_TITLES.get(k, k)
    if res["mode"] == "cv":
        return f"Source: `{Path(res['source']).name}` ({kind('train')}), {res['settings']['folds']}-fold " \
               f"cross-validation."
    return f"Trained on `{Path(res['train']).name}` ({kind('train')}), tested on `{Path(res['test']).name}` " \
           f"({kind('test')})."


def _intro_lines(res: dict[str, Any]) -> list[str]:
    """The title, the source, the samples and the network's settings."""
    st = res["settings"]
    net = st["network"]
    lines = ["# The grasp-success study", "",
             "Three grasp representations for predicting grasp success from the object's point cloud with a "
             "PointNet++ (single-scale grouping) classifier, as in Toskov and Cosgun, \"Supermarket-6DoF: A "
             "Real-World Grasping Dataset and Grasp Pose Representation Analysis\".", "",
             _source_line(res), ""]
    for part, d in res["data"].items():
        what = "Samples" if len(res["data"]) == 1 else f"{part.capitalize()} samples"
        lines.append(f"{what}: {d['samples']} attempts of {d['objects']} objects, success rate "
                     f"{_pct(d['success_rate'])}%, stable rate {_pct(d['stable_rate'])}%"
                     + (f", {d['dropped']} dropped (no object points)" if d["dropped"] else "") + ".")
    lines += ["",
              f"Network: `{st['width']}` width (SA1 {net['npoint1']} centroids, r {net['radius1']}, "
              f"{net['nsample1']} points, MLP {tuple(net['mlp1'])}; SA2 {net['npoint2']}, r {net['radius2']}, "
              f"{net['nsample2']}, MLP {tuple(net['mlp2'])}; SA3 MLP {tuple(net['mlp3'])}; FC {tuple(net['fc'])}), "
              f"{st['points']} object points with normals; {st['epochs']} epochs, Adam lr {st['learning_rate']} "
              f"x {st['lr_gamma']} every {st['lr_step_epochs']} epochs, weight decay {st['weight_decay']}, batch "
              f"{st['batch_size']}, seed {st['seed']}, device {st['device']} (torch {st['torch']}, "
              f"{st['threads']} threads).", ""]
    return lines


def _overall_table(res: dict[str, Any], cv: bool) -> list[str]:
    """The overall accuracy table: each representation, the majority classes, and the paper."""
    labels, reps = res["settings"]["labels"], res["settings"]["representations"]
    head = "| representation |"
    rule = "| --- |"
    for lab in labels:
        head += f" {lab}: last epoch | {lab}: best epoch | {lab}: paper |"
        rule += " ---: | ---: | ---: |"
    lines = [head, rule]
    for rep in reps:
        row = f"| {REPRESENTATION_TITLES[rep]} |"
        for lab in labels:
            r = res["runs"][rep][lab]
            pm, ps = PAPER_ACCURACY[lab][rep]
            paper = f"{pm:.1f}" + (f" ± {ps:.1f}" if ps is not None else "")
            row += f" {_pm(r['final_mean'], r['final_std'], cv)} | {_pm(r['best_mean'], r['best_std'], cv)} | " \
                   f"{paper} |"
        lines.append(row)
    first = res["runs"][reps[0]]
    row = "| Majority class |"
    for lab in labels:
        r = first[lab]
        row += f" {_pm(r['majority_mean'], r['majority_std'], cv)} | | |"
    lines.append(row)
    if all("object_majority_mean" in first[lab] for lab in labels):
        row = "| Majority class of the object |"
        for lab in labels:
            r = first[lab]
            row += f" {_pm(r['object_majority_mean'], r['object_majority_std'], cv)} | | |"
        lines.append(row)
    return lines


def _ranking_lines(res: dict[str, Any]) -> list[str]:
    """Per label, the measured order of the representations against the paper's."""
    lines = []
    for lab in res["settings"]["labels"]:
        got = ranking(res, lab)
        m = ranking_matches_paper(res, lab)
        if m is None:
            continue
        accs = [res["runs"][r][lab]["final_mean"] for r in got]
        order = REPRESENTATION_TITLES[got[0]].lower()
        for prev, r, acc in zip(accs, got[1:], accs[1:]):
            order += (" = " if acc == prev else " > ") + REPRESENTATION_TITLES[r].lower()
        tied = any(a == b for a, b in zip(accs, accs[1:]))
        lines.append(f"Ranking, `{lab}`, last epoch: {order} — "
                     + ("as in the paper." if m and not tied else
                        "not the paper's order (gripper > grasp frame > pose)."))
    return lines


def _paired_lines(res: dict[str, Any]) -> list[str]:
    """Cross-validation: the paired per-fold differences between representations (none without two of them)."""
    labels, reps = res["settings"]["labels"], res["settings"]["representations"]
    pairs = [(a, b) for a, b in (("gripper", "grasp_frame"), ("grasp_frame", "pose"), ("gripper", "pose"))
             if a in reps and b in reps]
    if not pairs:
        return []
    lines = ["Paired over the folds (the same folds for every representation): difference of test accuracy "
             "after the last epoch, mean ± std in points, and the folds in which the first is better.", "",
             "| difference |" + "".join(f" {lab} |" for lab in labels), "| --- |" + " ---: |" * len(labels)]
    for a, b in pairs:
        row = f"| {REPRESENTATION_TITLES[a]} - {REPRESENTATION_TITLES[b].lower()} |"
        for lab in labels:
            d = paired_difference(res, lab, a, b)
            row += f" {100 * d.mean():+.1f} ± {100 * d.std():.1f} ({int((d > 0).sum())}/{d.size}) |"
        lines.append(row)
    lines.append("")
    return lines


def _overall_lines(res: dict[str, Any], cv: bool) -> list[str]:
    labels = res["settings"]["labels"]
    lines = ["## Overall accuracy", "",
             ("Test accuracy (%) " + ("mean ± std over the folds" if cv else "on the test directory")
              + ": after the last epoch, and at the best epoch (the dataset repository's measure: the best test "
              "accuracy over the epochs, optimistic). \"Majority class\" predicts the training set's more "
              "frequent label for every attempt; \"majority class of the object\" predicts the more frequent training "
              "label of the attempt's object (what knowing the object alone is worth). Paper: the real dataset, "
              "best epoch."), ""]
    lines += _overall_table(res, cv)
    lines.append("")
    lines.append("Labels: " + "; ".join(f"`{lab}` = {LABEL_TITLES[lab]}" for lab in labels) + ".")
    lines.append("")
    lines += _ranking_lines(res)
    lines.append("")
    if cv:
        lines += _paired_lines(res)
    return lines


def _per_object_lines(res: dict[str, Any], cv: bool) -> list[str]:
    labels, reps = res["settings"]["labels"], res["settings"]["representations"]
    lines = ["## Per-object accuracy", "",
             "Test accuracy (%) after the last epoch, " + ("every attempt counted once in the fold that held it "
                                                           "out" if cv else "on the test directory") + "; "
             "n = attempts, positive = the label's positive rate of the object.", ""]
    names = res["object_names"]
    head = "| id | object | n |"
    rule = "| ---: | --- | ---: |"
    for lab in labels:
        head += f" {lab}: positive |" + "".join(f" {lab}: {rep} |" for rep in reps)
        rule += " ---: |" + " ---: |" * len(reps)
    lines += [head, rule]
    oids = sorted({int(o) for rep in reps for lab in labels for o in res["runs"][rep][lab]["per_object"]})
    for oid in oids:
        po = res["runs"][reps[0]][labels[0]]["per_object"].get(str(oid))
        row = f"| {oid} | {names.get(str(oid), oid)} | {po['n'] if po else '-'} |"
        for lab in labels:
            p0 = res["runs"][reps[0]][lab]["per_object"].get(str(oid))
            row += f" {_pct(p0['positive_rate']) if p0 else '-'} |"
            for rep in reps:
                p = res["runs"][rep][lab]["per_object"].get(str(oid))
                row += f" {_pct(p['acc']) if p else '-'} |"
        lines.append(row)
    lines.append("")
    lines += ["![accuracy against epochs](accuracy.png)", "", "![per-object accuracy](per_object.png)", ""]
    return lines


def _timing_lines(res: dict[str, Any]) -> list[str]:
    names = res["object_names"]
    t = res["timing"]
    lines = ["## Timing", "",
             f"Loading and preprocessing {t['load_s']:.1f} s; sampling and grouping "
             + ", ".join(f"{rep} {s:.1f} s" for rep, s in t["prepare_s"].items())
             + "; training " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in t["train_s"].items())
             + f" ({res['settings'].get('jobs', 1)} at a time)"
             + "; median epoch " + ", ".join(f"{k} {v:.1f} s" for k, v in t["epoch_s"].items())
             + f"; {t['total_s'] / 60:.1f} min in all.", ""]
    if res["dropped"]:
        lines += [f"Dropped attempts ({len(res['dropped'])}): "
                  + ", ".join(f"{names.get(str(o), o)}/{a} ({why})" for o, a, why in res["dropped"][:20])
                  + (" ..." if len(res["dropped"]) > 20 else ""), ""]
    return lines


def markdown(res: dict[str, Any]) -> str:
    """``report.md``: the study's settings, the overall and per-object accuracy, and its timing."""
    cv = res["mode"] == "cv"
    lines = _intro_lines(res) + _overall_lines(res, cv) + _per_object_lines(res, cv) + _timing_lines(res)
    return "\n".join(lines)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


COLORS = {"pose": "#4c72b0", "grasp_frame": "#dd8452", "gripper": "#55a868"}


def accuracy_plot(res: dict[str, Any]) -> bytes:
    import matplotlib  # late: a second of import time, for the figures alone (headless: Agg)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    labels, reps = res["settings"]["labels"], res["settings"]["representations"]
    fig, axes = plt.subplots(1, len(labels), figsize=(5.2 * len(labels), 3.8), squeeze=False)
    for ax, lab in zip(axes[0], labels):
        for rep in reps:
            curves = np.array([f["curve"]["test_acc"] for f in res["runs"][rep][lab]["folds"]]) * 100
            mean, std = curves.mean(axis=0), curves.std(axis=0)
            x = np.arange(1, mean.size + 1)
            ax.plot(x, mean, color=COLORS[rep], label=REPRESENTATION_TITLES[rep], marker="o" if x.size < 8 else None)
            if curves.shape[0] > 1:
                ax.fill_between(x, mean - std, mean + std, color=COLORS[rep], alpha=0.25, linewidth=0)
        maj = 100 * res["runs"][reps[0]][lab]["majority_mean"]
        ax.axhline(maj, color="0.4", linestyle="--", linewidth=1, label="majority class")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("epoch")
        ax.set_ylabel("test accuracy (%)")
        ax.set_title(f"label: {lab}")
        ax.grid(True, alpha=0.4)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def per_object_plot(res: dict[str, Any]) -> bytes:
    import matplotlib  # late: as in accuracy_plot
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, reps = res["settings"]["labels"], res["settings"]["representations"]
    names = res["object_names"]
    oids = sorted({int(o) for rep in reps for o in res["runs"][rep][labels[0]]["per_object"]})
    fig, axes = plt.subplots(len(labels), 1, figsize=(max(6.0, 0.6 * len(oids) + 2), 3.4 * len(labels)),
                             squeeze=False)
    x = np.arange(len(oids))
    w = 0.8 / len(reps)
    for ax, lab in zip(axes[:, 0], labels):
        for i, rep in enumerate(reps):
            po = res["runs"][rep][lab]["per_object"]
            acc = [100 * po[str(o)]["acc"] if str(o) in po else 0.0 for o in oids]
            ax.bar(x - 0.4 + w * (i + 0.5), acc, w, color=COLORS[rep], label=REPRESENTATION_TITLES[rep])
        po = res["runs"][reps[0]][lab]["per_object"]
        maj = [100 * max(po[str(o)]["positive_rate"], 1 - po[str(o)]["positive_rate"]) if str(o) in po else np.nan
               for o in oids]
        ax.scatter(x, maj, marker="_", s=260, color="black", zorder=3, label="the object's majority label")
        ax.set_xticks(x, [names.get(str(o), str(o)).replace("_", " ") for o in oids], rotation=60, ha="right",
                      fontsize=8)
        ax.set_ylim(0, 122)
        ax.set_yticks([0, 20, 40, 60, 80, 100])
        ax.set_ylabel("test accuracy (%)")
        ax.set_title(f"Per-object accuracy, label: {lab}")
        ax.legend(loc="upper center", fontsize=7, ncol=len(reps) + 1, frameon=False)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def write_study_report(res: dict[str, Any], out: Path) -> list[Path]:
    """Write ``report.md``, ``results.json``, ``accuracy.png`` and ``per_object.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, bytes | str] = {"accuracy.png": accuracy_plot(res), "per_object.png": per_object_plot(res),
             "results.json": json.dumps(res, indent=1), "report.md": markdown(res)}
    paths = []
    for name, data in files.items():
        atomic_write(out / name, data)
        paths.append(out / name)
    return paths

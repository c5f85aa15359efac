"""`collect.py report DIR`: a per-object table and the success-vs-stable plot of a campaign.

Reads only the configuration and the journal, and refuses (exit 2) a campaign that is still running, a malformed
journal line (naming the file and the line) or records that break the protocol's rules (``check`` lists them);
an interrupted campaign is reported, with the attempts it lacks named. Both files are written atomically.
``report.md``: per object the attempts, valid attempts, successes, stable successes and
successes that failed the stability test (counts and rates), the totals, and the campaign's aggregates against the
real dataset's (:mod:`rig.campaign.aggregates`: the rates with 95% intervals, the top pool's success, the share of
bottom-pool picks, instability by mass). ``success_vs_stable.png``: the
success rate and stable rate per object, side by side, like the paper's figure.
"""

from __future__ import annotations

from pathlib import Path

from rig.atomic import atomic_path, atomic_write
from rig.campaign.aggregates import aggregates, comparison_lines
from rig.campaign.check import readable_campaign
from rig.campaign.journal import summarize
from rig.errors import InputError
from rig.model.objects import catalog


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def write_report(directory: Path) -> list[Path]:
    directory = Path(directory)
    camp, gaps = readable_campaign(directory, "report")
    cfg = camp.config
    objects = camp.objects
    kept = [r for r in camp.records() if r.object in objects]
    if not kept:
        raise InputError(f"{directory}: the journal holds no episodes")
    records = [r.to_json() for r in kept]        # the lines' values, as the summary and the aggregates read them
    s = summarize(records, objects)
    lines = [f"# Campaign report: {directory.resolve().name}", "",
             f"Seed {camp.seed}, {len(objects)} objects x {cfg.protocol.attempts} attempts "
             f"({cfg.protocol.upright} upright), protocol preset `{cfg.protocol.preset}`, "
             f"grip force {cfg.gripper.force_n} N.", "",
             "| object | attempts | valid | success | stable | success, not stable | success rate | stable rate |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name in objects:
        b = s["objects"][name]
        lines.append(f"| {name} | {b['attempts']} | {b['valid']} | {b['success']} | {b['stable']} | "
                     f"{b['success_not_stable']} | {_pct(b['success_rate'])} | {_pct(b['stable_rate'])} |")
    t = s["total"]
    lines.append(f"| **total** | {t['attempts']} | {t['valid']} | {t['success']} | {t['stable']} | "
                 f"{t['success_not_stable']} | {_pct(t['success_rate'])} | {_pct(t['stable_rate'])} |")
    masses = {row["name"]: float(row["mass_kg"]) for row in catalog()}
    lines += [""] + comparison_lines(aggregates(records, masses))
    if gaps["missing"]:
        n_miss = sum(len(v) for v in gaps["missing"].values())
        lines += [f"**Incomplete campaign**: {n_miss} attempt(s) not run yet (" + "; ".join(
            f"{k}: {len(v)}" for k, v in gaps["missing"].items()) + "); `run ... --resume` finishes it.", ""]

    def by_reason(reasons_list: list[str]) -> str:
        reasons: dict[str, int] = {}
        for text in reasons_list:
            key = str(text).split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        return ", ".join(f"{k} ({v})" for k, v in sorted(reasons.items()))

    invalid = [r for r in kept if r.invalid is not None]
    if invalid:
        lines += ["Attempts left invalid (no labelled try) by reason: "
                  + by_reason([str(r.invalid) for r in invalid]) + " (" + ", ".join(str(r.episode_id) for r in invalid)
                  + ")", ""]
    tries = [t["invalid"] for r in kept for t in (r.retries or [])]
    if tries:
        lines += [f"Invalid tries retried with a fresh seed ({len(tries)}; each attempt's `retries` in the journal "
                  f"names them) by reason: " + by_reason(tries), ""]
    lines += ["![success vs stable](success_vs_stable.png)", ""]
    md = directory / "report.md"

    import matplotlib  # late: a second of import time, for the figure alone (headless: Agg)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    sr = [s["objects"][n]["success_rate"] or 0.0 for n in objects]
    st = [s["objects"][n]["stable_rate"] or 0.0 for n in objects]
    x = np.arange(len(objects))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(objects) + 2), 4.2))
    ax.bar(x - 0.2, sr, 0.4, label="success rate", color="#4c72b0")
    ax.bar(x + 0.2, st, 0.4, label="stable rate", color="#dd8452")
    ax.set_xticks(x, [n.replace("_", " ") for n in objects], rotation=60, ha="right", fontsize=8)
    ax.set_ylim(0, 1.15)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_ylabel("rate")
    ax.set_title("Success rate vs stable success rate per object")
    ax.legend(loc="upper right", ncol=2, frameon=False)
    fig.tight_layout()
    png = directory / "success_vs_stable.png"
    try:
        with atomic_path(png) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    atomic_write(md, "\n".join(lines))
    return [md, png]

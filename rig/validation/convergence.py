"""Do the labels depend on the numerics? A campaign's executed grasps, run again as given grasps.

The campaign's own attempts are run first (every object, ``attempts`` attempts each, the campaign's seeds,
placement schedule, scan cycle and balancing rule, at the rig's settings). Each valid attempt that executed a
grasp then becomes a *given grasp*: the executed grasp in the object's frame (noise included), on the
attempt's recorded rest pose (``EpisodeSpec.placed_world_T_object``), with the attempt's seed (so the same
pad friction and every other draw), the scan and the ratio. It is run again

- ``reference``: at the rig's settings (the given-grasp path itself must reproduce the labels);
- ``half step``: ``physics.timestep_s`` and ``physics.close_timestep_s`` halved;
- ``2x solver``: twice the solver iterations and a 100x tighter tolerance;

and the success and stability labels of each variant are compared with the reference's. The bar: at
least 97% of the grasps keep both labels. ``python -m rig.validation.convergence --objects all --attempts 16``
prints the table (docs/physics.md gives the figures of the release).

Placement is not part of the comparison: a dropped object tumbles chaotically, so its rest pose differs at
another step without any label being wrong; the given rest pose takes that out.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

import numpy as np

from rig.campaign import protocol
from rig.campaign.stream import run_attempt
from rig.config import Config
from rig.episode.context import EpisodeSpec
from rig.episode.phases.place import PlaceResult
from rig.episode.phases.select import SelectResult
from rig.episode.runner import EpisodeRunner
from rig.model.objects import catalog
from rig.validation.variants import VARIANTS, variants

REQUIRED_AGREEMENT = 0.97


@dataclass(frozen=True)
class GivenGrasp:
    """One executed grasp of the campaign, as the variants run it again."""

    object: str
    attempt: int
    spec: EpisodeSpec
    campaign_labels: tuple          # (success, stable) of the campaign's own attempt


def executed_grasps(config: Config, name: str, object_id: int, attempts: int, upright: int,
                    campaign_seed: int) -> list[GivenGrasp]:
    """The object's campaign attempts at ``config``, as given grasps (module docstring)."""
    runner = EpisodeRunner(config, name, record_streams=False, calibration_seed=campaign_seed)
    out: list[GivenGrasp] = []
    history: list[dict] = []
    try:
        schedule = protocol.placement_schedule(attempts, upright)
        for attempt in range(attempts):
            ratio = protocol.success_ratio(history)
            ctx = run_attempt(runner, config, campaign_seed, object_id, attempt, schedule[attempt], ratio)
            rec = ctx.record
            history.append({"invalid": rec.invalid, "success": rec.success})
            if rec.invalid is not None or rec.success is None or rec.scan_index is None or rec.seed is None:
                continue
            w_T_o = ctx.result(PlaceResult).world_T_object
            w_T_g = ctx.result(SelectResult).world_T_grasp
            spec = EpisodeSpec(attempt=attempt, placement=schedule[attempt], scan_index=rec.scan_index,
                               seed=rec.seed, success_ratio_before=ratio,
                               grasp_object_T=np.linalg.inv(w_T_o) @ w_T_g, placed_world_T_object=w_T_o)
            out.append(GivenGrasp(name, attempt, spec, (rec.success, rec.stable)))
    finally:
        runner.close()
    return out


def run_study(objects: list[str], attempts: int, campaign_seed: int = 7, config: Config | None = None,
              progress=None) -> list[dict]:
    """One row per executed grasp: its labels in the campaign and under each variant."""
    cfg = config or Config()
    ids = {row["name"]: row["id"] for row in catalog()}
    upright = round(attempts * cfg.protocol.upright / cfg.protocol.attempts)     # the paper's proportion
    rows = []
    for name in objects:
        grasps = executed_grasps(cfg, name, ids[name], attempts, upright, campaign_seed)
        labels: dict[str, list] = {}
        for vname, vcfg in variants(cfg).items():
            runner = EpisodeRunner(vcfg, name, record_streams=False, calibration_seed=campaign_seed)
            try:
                labels[vname] = []
                for g in grasps:
                    rec = runner.run_episode(g.spec).record
                    labels[vname].append(None if rec.invalid else (rec.success, rec.stable))
            finally:
                runner.close()
        for i, g in enumerate(grasps):
            row = {"object": name, "attempt": g.attempt, "campaign": list(g.campaign_labels)}
            row.update({v: (list(labels[v][i]) if labels[v][i] is not None else None) for v in labels})
            rows.append(row)
            if progress:
                progress(row)
    return rows


def agreement(rows: list[dict], variant: str, against: str = "reference") -> tuple[int, int, int]:
    """(grasps whose success and stability labels agree, grasps executed under both, grasps not executed under
    one of the two) between two variants. A given grasp is not executed when its pre-grasp pose is refused in the
    settled placement (the drop settles a little differently with the step): it has no label to compare."""
    pairs = [(r[against], r[variant]) for r in rows]
    both = [(a, b) for a, b in pairs if a is not None and b is not None]
    return sum(a == b for a, b in both), len(both), len(pairs) - len(both)


def summary(rows: list[dict]) -> list[str]:
    lines = []
    for v in VARIANTS:
        against = "campaign" if v == "reference" else "reference"
        k, n, skipped = agreement(rows, v, against)
        rate = k / n if n else float("nan")
        flips = [(r[against], r[v]) for r in rows if r[against] is not None and r[v] is not None
                 and r[against] != r[v]]
        lines.append(f"{v:10s} vs {against:9s}: {k}/{n} agree ({100 * rate:.1f}%)"
                     + ("" if v == "reference" else f", bar {100 * REQUIRED_AGREEMENT:.0f}%")
                     + (f"; {skipped} not executed under one of the two" if skipped else "")
                     + (f"; flips {flips[:8]}" if flips else ""))
    stable = {v: sum(bool(r[v] and r[v][1]) for r in rows) for v in VARIANTS}
    lines.append("stable labels: " + ", ".join(f"{v} {k}" for v, k in stable.items()))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rig.validation.convergence", description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="all", help="comma-separated names, or all")
    ap.add_argument("--attempts", type=int, default=16, help="attempts per object")
    ap.add_argument("--seed", type=int, default=7, help="campaign seed")
    ap.add_argument("--json", action="store_true", help="one JSON row per grasp, then the summary")
    a = ap.parse_args(argv)
    names = [r["name"] for r in catalog()] if a.objects == "all" else a.objects.split(",")
    known = {r["name"] for r in catalog()}
    bad = [n for n in names if n not in known]
    if bad or a.attempts < 1:
        print(f"error: {'unknown object ' + bad[0] if bad else '--attempts must be at least 1'}", file=sys.stderr)
        return 2
    rows = run_study(names, a.attempts, a.seed,
                     progress=(lambda r: print(json.dumps(r), flush=True)) if a.json else None)
    for line in summary(rows):
        print(line)
    rates = [k / n if n else 0.0 for k, n, _ in (agreement(rows, v) for v in ("half step", "2x solver"))]
    return 0 if min(rates) >= REQUIRED_AGREEMENT else 1


if __name__ == "__main__":
    raise SystemExit(main())

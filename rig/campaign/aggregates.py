"""A campaign's aggregate figures against the real dataset's (facts §1; docs/reality_gap.md, "Calibration").

Only aggregates are compared (the real per-object outcomes are a held-out test of the rig): the success,
stable and success-but-not-stable rates of the valid attempts with binomial 95% intervals (Wilson score), the
top pool's success rate and the share of bottom-pool picks (the real rig stayed below 80% on every object, so it
ran almost entirely from the top pool), and the relation of object mass to instability (the paper: the four
objects whose stability suffered most all weigh over 600 g).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict

REAL = {"attempts": 1500, "success": 834, "stable": 592}     # facts §1
HEAVY_KG = 0.6                                                # the paper's "over 600 g"
TOLERANCE = 0.05                                              # "within 5 points" of the real rates


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k / n (95% for z = 1.96)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class Rate:
    k: int
    n: int

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else math.nan

    @property
    def ci(self) -> tuple[float, float]:
        return wilson(self.k, self.n)

    def fmt(self) -> str:
        lo, hi = self.ci
        return f"{100 * self.value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({self.k}/{self.n})"


def _spearman(x: list[float], y: list[float]) -> float:
    def ranks(v):
        order = sorted(range(len(v)), key=lambda i: v[i])
        r = [0.0] * len(v)
        i = 0
        while i < len(order):
            j = i
            while j + 1 < len(order) and v[order[j + 1]] == v[order[i]]:
                j += 1
            for k in range(i, j + 1):
                r[order[k]] = (i + j) / 2.0
            i = j + 1
        return r
    if len(x) < 3:
        return math.nan
    rx, ry = ranks(x), ranks(y)
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry))
    sx = math.sqrt(sum((a - mx) ** 2 for a in rx))
    sy = math.sqrt(sum((b - my) ** 2 for b in ry))
    return sxy / (sx * sy) if sx and sy else math.nan


class _ObjectCounts(TypedDict):
    mass_kg: float | None       # None for an object the catalogue has no mass for
    n: int                      # valid attempts
    success: int
    unstable: int               # successes that failed the stability test


def aggregates(records: list[dict], masses_kg: dict[str, float]) -> dict:
    """The figures of one campaign's journal records (``masses_kg``: object name -> mass)."""
    valid = [r for r in records if r.get("invalid") is None]
    n = len(valid)
    s = sum(1 for r in valid if r.get("success"))
    st = sum(1 for r in valid if r.get("stable"))
    top = [r for r in valid if r.get("pool") == "top"]
    bottom = [r for r in valid if r.get("pool") == "bottom"]
    per: dict[str, _ObjectCounts] = {}
    for name in sorted({r["object"] for r in valid}):
        rs = [r for r in valid if r["object"] == name]
        succ = [r for r in rs if r.get("success")]
        per[name] = {"mass_kg": masses_kg.get(name), "n": len(rs), "success": len(succ),
                     "unstable": sum(1 for r in succ if not r.get("stable"))}

    def unstable_share(names):
        su = sum(per[k]["success"] for k in names)
        return Rate(sum(per[k]["unstable"] for k in names), su)

    heavy = [k for k, v in per.items() if (v["mass_kg"] or 0) > HEAVY_KG]
    light = [k for k, v in per.items() if (v["mass_kg"] or 0) <= HEAVY_KG]
    masses = {k: m for k, v in per.items() if v["success"] and (m := v["mass_kg"]) is not None}
    with_success = list(masses)
    rho = _spearman([masses[k] for k in with_success],
                    [per[k]["unstable"] / per[k]["success"] for k in with_success])
    ranked = sorted(with_success, key=lambda k: -per[k]["unstable"] / max(per[k]["n"], 1))   # success - stable
    return {
        "attempts": len(records), "valid": n,
        "success": Rate(s, n), "stable": Rate(st, n), "success_not_stable": Rate(s - st, n),
        "top_success": Rate(sum(1 for r in top if r.get("success")), len(top)),
        "bottom_share": Rate(len(bottom), n),
        "unstable_heavy": unstable_share(heavy), "unstable_light": unstable_share(light),
        "heavy_objects": heavy, "mass_instability_spearman": rho,
        "largest_stability_drop": ranked[:4],
    }


def real_rates() -> dict[str, Rate]:
    n, s, st = REAL["attempts"], REAL["success"], REAL["stable"]
    return {"success": Rate(s, n), "stable": Rate(st, n), "success_not_stable": Rate(s - st, n)}


def comparison_lines(a: dict) -> list[str]:
    """Markdown lines: the campaign's aggregates against the real dataset's."""
    real = real_rates()
    lines = ["## Against the real dataset (aggregates only)", "",
             "| figure | this campaign (95% interval) | real dataset | within 5 points |", "| --- | --- | --- | --- |"]
    for key, label in (("success", "success"), ("stable", "stable"),
                       ("success_not_stable", "success, not stable")):
        d = abs(a[key].value - real[key].value)
        lines.append(f"| {label} | {a[key].fmt()} | {real[key].fmt()} | {'yes' if d <= TOLERANCE else 'no'} "
                     f"({100 * (a[key].value - real[key].value):+.1f}) |")
    lines += [f"| top-pool success | {a['top_success'].fmt()} | about 55% (it ran from the top pool) | |",
              f"| bottom-pool picks | {a['bottom_share'].fmt()} | few (below 80% on every object) | |",
              "", f"Instability by mass: of the successes, {a['unstable_heavy'].fmt()} unstable on the objects over "
              f"600 g ({', '.join(a['heavy_objects']) or 'none'}) and {a['unstable_light'].fmt()} on the lighter "
              f"ones; Spearman rank correlation of mass and the unstable share of successes "
              f"{a['mass_instability_spearman']:+.2f}. The paper: the four objects whose stability suffered most all "
              f"weigh over 600 g. Here the four with the largest drop from success to stable: "
              f"{', '.join(a['largest_stability_drop'])}.", ""]
    return lines

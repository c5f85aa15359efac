"""The campaign's aggregates against the real dataset's (rig/campaign/aggregates.py)."""

from __future__ import annotations

import pytest

from rig.campaign.aggregates import aggregates, comparison_lines, real_rates, wilson


def test_wilson_interval():
    lo, hi = wilson(834, 1500)                     # the real success rate
    assert lo == pytest.approx(0.531, abs=0.002) and hi == pytest.approx(0.581, abs=0.002)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
    assert wilson(5, 10)[0] < 0.5 < wilson(5, 10)[1]


def _rec(obj, success, stable, pool="top", invalid=None):
    return {"object": obj, "success": success, "stable": stable, "pool": pool, "invalid": invalid}


def test_aggregates_count_rates_pools_and_mass_instability():
    recs = ([_rec("heavy", True, False)] * 6 + [_rec("heavy", True, True)] * 2 + [_rec("heavy", False, False)] * 2
            + [_rec("light", True, True, "bottom")] * 8 + [_rec("light", False, False)] * 2
            + [_rec("mid", True, True)] * 5 + [_rec("mid", True, False)] * 1 + [_rec("mid", False, False)] * 4
            + [_rec("light", None, None, invalid="no reachable pick")])
    a = aggregates(recs, {"heavy": 0.9, "light": 0.1, "mid": 0.4})
    assert a["valid"] == 30 and a["attempts"] == 31
    assert (a["success"].k, a["stable"].k, a["success_not_stable"].k) == (22, 15, 7)
    assert a["bottom_share"].k == 8 and a["top_success"].value == pytest.approx(14 / 22)
    assert a["heavy_objects"] == ["heavy"] and a["unstable_heavy"].value == pytest.approx(6 / 8)
    assert a["unstable_light"].value == pytest.approx(1 / 14)
    assert a["mass_instability_spearman"] == pytest.approx(1.0)
    assert a["largest_stability_drop"][0] == "heavy"
    text = "\n".join(comparison_lines(a))
    assert "73.3%" in text and "55.6%" in text and real_rates()["stable"].k == 592

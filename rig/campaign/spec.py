"""What a campaign is: its configuration, objects, seed and directory (:class:`CampaignSpec`), and the seeds of a
run of several campaigns (``run --seed 0,1,2``: one campaign per seed, each in ``DIR/seed_<seed>/``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from rig.behaviour import stamp
from rig.campaign.digests import rig_digests
from rig.config import Config, load_config
from rig.errors import MAX_SEED, InputError
from rig.model.objects import catalog, resolve_objects

__all__ = ["MAX_SEEDS", "CampaignSpec", "campaign_specs", "format_seeds", "parse_seeds", "seed_dir"]

#: The most campaigns one run takes (``--seed 0-9999``: 15 million episodes of the default protocol).
MAX_SEEDS = 10_000


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign is: the configuration, the objects, the seed and the output directory."""

    config: Config
    objects: tuple[str, ...]
    object_ids: tuple[int, ...]
    seed: int
    out: Path
    config_source: str = "the default configuration"
    #: the digests of the files the campaign's episodes depend on (:func:`rig.campaign.digests.rig_digests`),
    #: taken once for all the seeds of a run; None: taken when the stamp is written
    digests: dict[str, Any] | None = dataclasses.field(default=None, compare=False)

    @classmethod
    def from_args(cls, objects: str, attempts: int | None, upright: int | None, seed: int,
                  config_path: str | None, out: str | Path) -> CampaignSpec:
        if str(out).strip() == "":
            raise InputError("--out '': an empty directory name (give the campaign directory)")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError(f"--seed {seed}: expected an integer 0..2^63-1")
        cfg = load_config(config_path)
        changes = {}
        if attempts is not None:
            changes["attempts"] = attempts
            if upright is None:
                # the paper's proportion (25 of 75 upright) when only the number of attempts is given
                upright = round(attempts * cfg.protocol.upright / cfg.protocol.attempts)
        if upright is not None:
            changes["upright"] = upright
        if changes:
            a = changes.get("attempts", cfg.protocol.attempts)
            u = changes.get("upright", cfg.protocol.upright)
            if u > a:
                raise InputError(f"--upright {u}: above --attempts {a}")
            cfg = cfg.replace(protocol=changes)
        names = resolve_objects(objects)
        ids = {row["name"]: int(row["id"]) for row in catalog()}
        return cls(config=cfg, objects=tuple(names), object_ids=tuple(ids[n] for n in names), seed=int(seed),
                   out=Path(out), config_source="the default configuration" if config_path is None
                   else f"config {config_path}", digests=rig_digests(names))

    def campaign_table(self) -> dict[str, Any]:
        """The ``[campaign]`` table of ``config.toml``: the seed, the objects and the stamp of the rig that makes
        the campaign: its behaviour and libraries (:func:`rig.behaviour.stamp`) and the digests of the files its
        episodes depend on (:mod:`rig.campaign.digests`)."""
        digests = self.digests if self.digests is not None else rig_digests(self.objects)
        return {"seed": self.seed, "objects": list(self.objects), "object_ids": list(self.object_ids), **stamp(),
                **digests}

    def config_text(self) -> str:
        d = self.config.to_dict()
        d["campaign"] = self.campaign_table()
        return tomli_w.dumps(d)


def parse_seeds(text: str, flag: str = "--seed") -> tuple[int, ...]:
    """``--seed`` (or the option ``flag``, which errors name): one seed, or several as a comma-separated list whose
    items may be inclusive ranges ``A-B`` (``0,1,2``, ``0-9``, ``3,10-12``); each 0..2^63-1, none twice, at most
    :data:`MAX_SEEDS`."""
    seeds: list[int] = []
    items = str(text).split(",")
    for item in items:
        item = item.strip()
        lo, dash, hi = item.partition("-")
        try:
            a = int(lo.strip(), 10)
            b = int(hi.strip(), 10) if dash else a
        except ValueError:
            raise InputError(f"{flag} {text}: {item!r} is not a seed (an integer, or a range A-B)") from None
        for v in (a, b):
            if not 0 <= v <= MAX_SEED:
                raise InputError(f"{flag} {text}: {v} is outside 0..2^63-1")
        if b < a:
            raise InputError(f"{flag} {text}: the range {item} runs backwards")
        if len(seeds) + (b - a + 1) > MAX_SEEDS:
            raise InputError(f"{flag} {text}: more than {MAX_SEEDS} seeds")
        seeds.extend(range(a, b + 1))
    if len(set(seeds)) != len(seeds):
        twice = next(v for v in seeds if seeds.count(v) > 1)
        raise InputError(f"{flag} {text}: seed {twice} is given twice")
    return tuple(seeds)


def format_seeds(seeds) -> str:
    """The ``--seed`` text of ``seeds`` (runs of three or more consecutive seeds as ranges):
    ``parse_seeds(format_seeds(s)) == tuple(s)``."""
    out, seeds, i = [], list(seeds), 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        if j - i >= 2:
            out.append(f"{seeds[i]}-{seeds[j]}")
        else:
            out += [str(v) for v in seeds[i:j + 1]]
        i = j + 1
    return ",".join(out)


def seed_dir(root: str | Path, seed: int) -> Path:
    """The campaign directory of ``seed`` in a run of several seeds into ``root``."""
    return Path(root) / f"seed_{int(seed)}"


def campaign_specs(objects: str, attempts: int | None, upright: int | None, seeds, config_path: str | None,
                   out: str | Path) -> list[CampaignSpec]:
    """The campaigns of ``run``: one seed, a campaign in ``out``; several, one campaign per seed in
    ``out/seed_<seed>/`` (:func:`seed_dir`), all with the same configuration and objects."""
    seeds = (seeds,) if isinstance(seeds, int) else tuple(seeds)
    if not seeds:
        raise InputError("--seed: no seed given")
    if str(out).strip() == "":
        raise InputError("--out '': an empty directory name (give the campaign directory)")
    first = CampaignSpec.from_args(objects, attempts, upright, seeds[0], config_path,
                                   out if len(seeds) == 1 else seed_dir(out, seeds[0]))
    rest = []
    for s in seeds[1:]:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SEED:
            raise InputError(f"--seed {s}: expected an integer 0..2^63-1")
        rest.append(dataclasses.replace(first, seed=int(s), out=seed_dir(out, s)))
    return [first, *rest]

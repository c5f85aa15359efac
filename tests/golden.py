"""The behaviour fingerprint of a small fixed campaign: its journal and every episode's message payloads.

A refactor must not change what the rig does. ``tests/test_golden.py`` runs this campaign and compares it with
``tests/data/golden_campaign.json``. A change that is meant to alter behaviour (a new physical model, a new
record field) bumps ``rig.behaviour.BEHAVIOUR_VERSION`` (campaigns made before it then refuse ``--resume``) and
regenerates the file on purpose::

    python tests/golden.py        # rewrites tests/data/golden_campaign.json

and says so in its commit; the script refuses to record a changed behaviour under the file's own behaviour
version. The fingerprint is only comparable under the same numerical libraries
(``rig.behaviour.NUMERICAL_LIBRARIES``), whose versions it records.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from rig.behaviour import BEHAVIOUR_VERSION, library_versions  # (the test imports them from here)

GOLDEN = Path(__file__).resolve().parent / "data" / "golden_campaign.json"
OBJECTS = "diced_tomatoes_can,salt,soap_box"
ATTEMPTS, UPRIGHT, SEED = 4, 2, 5


def fingerprint(out: Path) -> dict:
    """Run the campaign into ``out`` and return its fingerprint (no wall times)."""
    from mcap.reader import make_reader

    from rig.campaign.journal import read_journal
    from rig.campaign.runner import CampaignSpec, run_campaign

    spec = CampaignSpec.from_args(objects=OBJECTS, attempts=ATTEMPTS, upright=UPRIGHT, seed=SEED,
                                  config_path=None, out=out)
    run_campaign(spec, workers=1, progress=False)
    journal = []
    for rec in read_journal(out):
        r = rec.to_json()
        r.pop("wall_time_s", None)
        journal.append(r)
    episodes = {}
    for path in sorted((out / "episodes").glob("*/*.mcap")):
        with open(path, "rb") as f:
            reader = make_reader(f)
            digests: dict[str, list] = {}
            for _, c, m in reader.iter_messages():
                d = digests.setdefault(c.topic, [0, hashlib.sha256()])
                d[0] += 1
                d[1].update(m.log_time.to_bytes(8, "little") + m.publish_time.to_bytes(8, "little") + m.data)
            msgs = {t: f"{n} {h.hexdigest()[:32]}" for t, (n, h) in sorted(digests.items())}
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            att = {a.name: hashlib.sha256(a.data).hexdigest()[:24] for a in reader.iter_attachments()}
        episodes[f"{path.parent.name}/{path.stem}"] = {"messages": msgs, "metadata": meta, "attachments": att}
    return {"behaviour_version": BEHAVIOUR_VERSION, "libraries": library_versions(), "journal": journal,
            "episodes": episodes}


def main() -> int:
    import tempfile
    with tempfile.TemporaryDirectory() as td:
        fp = fingerprint(Path(td) / "c")
    if GOLDEN.exists():
        old = json.loads(GOLDEN.read_text())
        same_stamp = old.get("behaviour_version") == BEHAVIOUR_VERSION and old.get("libraries") == fp["libraries"]
        if same_stamp and (old["journal"], old["episodes"]) != (fp["journal"], fp["episodes"]):
            print(f"the behaviour changed under behaviour version {BEHAVIOUR_VERSION}: bump "
                  f"rig.behaviour.BEHAVIOUR_VERSION, then regenerate", file=sys.stderr)
            return 1
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}: {len(fp['journal'])} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())

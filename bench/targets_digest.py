"""Digest of the targets a node sent: sha256 over the serialised bytes of every `/joint_commands`
and trajectory-controller message of each bag under a folder, in bag order (a message equal
to the one before it on its topic, a lockstep repeat, is counted as `_repeats`, not digested).

Used to show a refactor changed no behaviour: run the demo and `preflight --quick --bags all`
in lockstep before and after, and compare the digests (`--compare A.json B.json`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from reemc_tools.bag import bag_topics, read_bag

# the command topics that carry targets (PAL's two leg controllers included)
TARGET_TOPICS = ("/joint_commands",)
COMMAND_SUFFIXES = ("/joint_trajectory", "/command")


def digest(bag: Path) -> dict[str, object]:
    topics = sorted(
        t for t in bag_topics(bag) if t in TARGET_TOPICS or t.endswith(COMMAND_SUFFIXES)
    )
    h = hashlib.sha256()
    n = repeats = 0
    last: dict[str, bytes] = {}
    for m in read_bag(bag, topics):
        # A lockstep peer that asks again gets the same answer again (a repeat): how many
        # repeats a run has depends on timing, not on the targets, so they are counted apart.
        if last.get(m.topic) == m.cdr:
            repeats += 1
            continue
        last[m.topic] = m.cdr
        # the serialised message: its stamp, joint names and float64 positions, byte for byte
        h.update(m.topic.encode() + b"\0" + m.cdr)
        n += 1
    return {"topics": topics, "messages": n, "sha256": h.hexdigest(), "_repeats": repeats}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("root", nargs="?", help="folder searched for bags (metadata.yaml)")
    p.add_argument("--out", help="write the digests as JSON here")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two digest files")
    a = p.parse_args(argv)
    if a.compare:
        da, db = (json.loads(Path(f).read_text()) for f in a.compare)

        def same(x: object, y: object) -> bool:
            strip = lambda d: {k: v for k, v in d.items() if not k.startswith("_")}  # noqa: E731
            return isinstance(x, dict) and isinstance(y, dict) and strip(x) == strip(y)

        bad = sorted(k for k in set(da) | set(db) if not same(da.get(k), db.get(k)))
        for k in bad:
            print(f"DIFFERS {k}: {da.get(k)} vs {db.get(k)}")
        print(f"{len(set(da) | set(db)) - len(bad)} equal, {len(bad)} differ")
        return 1 if bad or not da else 0
    root = Path(a.root)
    out = {
        str(b.parent.relative_to(root)): digest(b.parent)
        for b in sorted(root.rglob("metadata.yaml"))
    }
    text = json.dumps(out, indent=1, sort_keys=True)
    if a.out:
        Path(a.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

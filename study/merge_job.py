"""``vlink merge``: combine the shard folders of one study into its summary, report and plots.

    vlink run configs/sim/clutter.yaml --episodes 3000 --shard 0/3 --out runs/c/0   # machine 0
    vlink run configs/sim/clutter.yaml --episodes 3000 --shard 1/3 --out runs/c/1   # machine 1
    vlink run configs/sim/clutter.yaml --episodes 3000 --shard 2/3 --out runs/c/2   # machine 2
    vlink merge runs/clutter runs/c/0 runs/c/1 runs/c/2

Shards of ``vlink run`` and ``vlink experiment`` (a study folder each), or of ``vlink
demo`` (its ``detector/`` and ``oracle/`` studies, and the combined report). The merged
folder holds the bytes the same command without ``--shard`` writes (``vlink demo``'s
``timing.json`` excepted: it sums the shards' wall times). Shards of different configs,
seeds, code or models, overlapping or missing scenes, and unfinished shards are refused,
each in one line (:mod:`vlink.study.merge`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vlink.jobs import JobParser, print_summary

TITLE_SUFFIX = ": detector"


def is_demo(folder: Path) -> bool:
    """Whether ``folder`` is a ``vlink demo`` output (its two studies, no manifest of its own)."""
    return (folder / "detector" / "study.json").is_file() and not (folder / "study.json").is_file()


def run(out: str | Path, folders: list[str | Path]) -> tuple[dict[str, Path], dict[str, object]]:
    """Merge ``folders`` into ``out``; the paths written and the headline numbers."""
    from vlink.errors import ConfigError
    from vlink.study.merge import merge_studies

    dirs = [Path(f) for f in folders]
    demo = {is_demo(d) for d in dirs}
    if len(demo) > 1:
        raise ConfigError("give shards of one job: some folders are vlink demo's, some not")
    if not demo.pop():
        from vlink.study.study import headline

        res = merge_studies(out, dirs)
        return res.outputs, {"shards": len(dirs), **headline(res)}
    from vlink.io import ensure_writable_dir
    from vlink.study.detector_study import write_comparison

    out = Path(out)
    det = merge_studies(out / "detector", [d / "detector" for d in dirs])
    ora = merge_studies(out / "oracle", [d / "oracle" for d in dirs])
    shards = []
    for d in dirs:
        try:
            shards.append(json.loads((d / "timing.json").read_text(encoding="utf-8"))["wall_s"])
        except (OSError, ValueError, KeyError):
            shards.append(None)
    wall = {k: sum(s[k] for s in shards if s) for k in ("detector", "oracle")}
    timing = {"wall_s": wall, "note": "sums over the shards' runs", "shards": shards}
    title = json.loads((dirs[0] / "detector" / "study.json").read_text())["title"]
    seed = det.episodes[0].seed if det.episodes else 0
    res = write_comparison(det, ora, seed, ensure_writable_dir(out),
                           title.removesuffix(TITLE_SUFFIX), timing)  # fmt: skip
    return res.outputs, {"shards": len(dirs), "episodes": len(det.episodes) + len(ora.episodes)}


def main(argv: list[str] | None = None) -> int:
    p = JobParser(
        prog="vlink merge",
        description=(__doc__ or "").strip().split("\n\n")[0],
        epilog=(__doc__ or "").strip().partition("\n\n")[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("out", metavar="OUT", help="folder of the merged study")
    p.add_argument("folders", nargs="+", metavar="DIR", help="the shards' folders")
    args = p.parse_args(argv)
    outputs, head = run(args.out, args.folders)
    print_summary("vlink merge", outputs, head)
    return 0

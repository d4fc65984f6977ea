"""Which Û_nav to read from a model that imagines the layout: the candidates, scored the same way.

The same as ``dipp model layout-fields`` (``dipp.eval.layout_fields`` holds the candidates, their
scores, the automatic choice of the blend and the export), kept under this name for the commands in
docs/experiments and the model cards:

    python benchmarks/bench_layout_fields.py --checkpoint CK --data ds50k [--pairs 400] [--split val]
        [--out fields.json] [--export DIR --weight W|auto [--card CARD.md]]

Choose on ``--split train`` and read the choice on ``val`` (houses never trained on). An export folder
that exists is replaced, as it was before the command existed.
"""

from __future__ import annotations

import sys

from dipp.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--export" in args and "--overwrite" not in args:
        args.append("--overwrite")
    main(["model", "layout-fields", *args], prog="bench_layout_fields.py")

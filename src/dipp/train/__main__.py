"""``python -m dipp.train`` / ``accelerate launch -m dipp.train`` / ``torchrun -m dipp.train``: the
``dipp train`` command itself, so the two take the same options (one parser). A launcher above the
command line, so the training stage itself never imports the command line."""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence

from dipp.cli import main as cli_main


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cli_main(["train", *(sys.argv[1:] if argv is None else argv)], prog="python -m dipp.train")


if __name__ == "__main__":
    main()

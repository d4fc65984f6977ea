"""An evaluation with the local planner's field kept (``PlannerConfig.keep_field_steps = 8``; the
default is 0 until the paired runs clear it) on val-v2's first 20 episodes of each goal (120),
into a result folder that ``dipp report`` pairs with a run of the old planner on the same episodes.

    python benchmarks/eval_kept_field.py AGENT OUT WORKERS [--checkpoint CK]

The folder's config.json records ``keep_field_steps``, so it resumes and is refused as ``dipp eval``'s are.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from dipp.eval import runner
from dipp.sim.valsets import shipped

KEPT_FIELD_STEPS = 8


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("agent")
    ap.add_argument("out")
    ap.add_argument("workers", type=int)
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args()
    base = runner._eval_config

    def kept(*args, **kwargs):
        cfg = base(*args, **kwargs)
        planner = replace(cfg.agent.planner, keep_field_steps=KEPT_FIELD_STEPS)
        return replace(cfg, agent=replace(cfg.agent, planner=planner))

    runner._eval_config = kept  # the one place an evaluation's EvalConfig is built
    runner.evaluate(a.agent, shipped("v2") / "episodes.json.gz", a.out, checkpoint=a.checkpoint,
                    per_category=20, workers=a.workers)


if __name__ == "__main__":
    main()

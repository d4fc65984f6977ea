"""An evaluation with planner settings other than the defaults (``PlannerConfig`` fields: the kept
field's ``keep_field_steps``, the frontier fallback's contrast rule, ...) on val-v2's first K episodes
of each goal, into a result folder that ``dipp report`` pairs with a run of the defaults on the same
episodes. ``dipp eval`` has no option per planner field; this is how a change is measured before it
becomes a default.

    python benchmarks/eval_planner.py AGENT OUT --planner FIELD=VALUE [--planner ...]
        [--checkpoint CK] [--per-category 20] [--workers 1] [--seed 0]

The folder's config.json records the planner as run, so it resumes and is refused as ``dipp eval``'s are.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from dipp.config import PlannerConfig
from dipp.eval import runner
from dipp.sim.valsets import shipped


def planner_changes(pairs: list[str]) -> dict:
    """FIELD=VALUE strings as PlannerConfig fields, the value read as JSON (8, 0.5, false)."""
    fields = {f.name: f for f in dataclasses.fields(PlannerConfig)}
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or name not in fields:
            raise SystemExit(f"--planner {pair!r}: expected FIELD=VALUE with FIELD one of {', '.join(fields)}")
        out[name] = json.loads(value)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("agent")
    ap.add_argument("out")
    ap.add_argument("--planner", action="append", required=True, help="FIELD=VALUE, a PlannerConfig field")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--per-category", type=int, default=20)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="seed of every episode, as dipp eval's --seed")
    a = ap.parse_args()
    changes = planner_changes(a.planner)
    base = runner._eval_config

    def changed(*args, **kwargs):
        cfg = base(*args, **kwargs)
        planner = dataclasses.replace(cfg.agent.planner, **changes)  # __post_init__ checks the values
        return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, planner=planner))

    runner._eval_config = changed  # the one place an evaluation's EvalConfig is built
    runner.evaluate(a.agent, shipped("v2") / "episodes.json.gz", a.out, checkpoint=a.checkpoint,
                    per_category=a.per_category, workers=a.workers, seed=a.seed)


if __name__ == "__main__":
    main()

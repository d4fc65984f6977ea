import json
import sys

import pytest
from typer.testing import CliRunner

from dipp.cli import app, main
from dipp.eval.report import build_report, claims, classify, load_run
from dipp.eval.report_common import interval_verdict
from dipp.eval.report_model import load_sampling
from dipp.eval.report_pairs import paired_difference

PNG = b"\x89PNG\r\n\x1a\n"


def nested_episodes(n, sr, spl, nr=None, dts=1.0):
    """n episode records whose first round(sr * n) succeed, with the run's mean SPL: two runs written so
    rank the same episodes alike, which is what the paired differences measure."""
    wins = round(sr * n)
    return [{"id": f"e{i:03d}", "scene": f"s{i // 10}", "category": "chair", "success": i < wins,
             "spl": spl / sr if i < wins else 0.0, "dts": 0.0 if i < wins else dts, "node_recall": nr}
            for i in range(n)]


def write_episodes(d, records):
    (d / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))


def write_run(root, name, agent, sr, spl, dts, *, nr=None, alpha=None, curriculum="stage1+2", checkpoint="ck",
              n=100, complete=True, n_errors=0, width=0.05, per_category=None, episodes=True, **extra):
    """A result folder: summary.json with these figures and, unless ``episodes`` is False, an
    episodes.jsonl of ``nested_episodes``."""
    d = root / name
    d.mkdir(parents=True)
    if episodes:
        write_episodes(d, nested_episodes(n, sr, spl, nr, dts))
    settings = {"agent": agent, "checkpoint": None, "sampler": "dpm++", "steps": 10, "guidance": 7.5,
                "alpha": alpha, "seed": 0}
    if agent.startswith("dipp"):
        settings["checkpoint"] = checkpoint
        settings["model"] = {"stage": 2, "step": 9000, "epoch": 3, "init": None}
        if curriculum is not None:
            settings["model"]["curriculum"] = curriculum
    ci = {k: [v - width, v + width] for k, v in (("sr", sr), ("spl", spl), ("dts", dts))}
    if nr is not None:
        ci["node_recall"] = [nr - width, nr + width]
    summary = {"agent": agent, "settings": settings, "sr": sr, "spl": spl, "dts": dts, "node_recall": nr, "n": n,
               "n_errors": n_errors, "complete": complete, "seconds": 12.0, "ci": ci,
               "per_category": per_category or {}, **extra}
    (d / "summary.json").write_text(json.dumps(summary))
    return d


def line_of(md, *needles):
    hits = [ln for ln in md.splitlines() if all(x in ln for x in needles)]
    assert hits, f"no line with {needles}"
    return hits[0]


@pytest.fixture
def full(tmp_path):
    """A set of runs where the fusion-vs-alpha-0 ordering fails and everything else holds."""
    cat = {"chair": {"sr": 0.9, "spl": 0.5, "dts": 0.3, "node_recall": 0.7, "n": 10},
           "tv": {"sr": 0.4, "spl": 0.2, "dts": 2.0, "node_recall": 0.5, "n": 5}}
    dirs = [
        write_run(tmp_path, "hier", "dipp-hier", 0.90, 0.60, 0.80, nr=0.70, per_category=cat),
        write_run(tmp_path, "fus05", "dipp-fusion", 0.70, 0.45, 1.10, alpha=0.5, nr=0.60),
        write_run(tmp_path, "fus00", "dipp-fusion", 0.75, 0.40, 1.50, alpha=0.0),
        write_run(tmp_path, "fus07", "dipp-fusion", 0.68, 0.41, 1.30, alpha=0.7),
        write_run(tmp_path, "s2only", "dipp-fusion", 0.50, 0.30, 2.40, alpha=0.5, curriculum="stage2-only"),
        write_run(tmp_path, "fbe", "fbe", 0.60, 0.30, 1.90,
                  per_category={"chair": {"sr": 0.7, "spl": 0.3, "dts": 1.0, "node_recall": None, "n": 10}}),
        write_run(tmp_path, "oracle", "oracle-potential", 0.95, 0.80, 0.20),
        write_run(tmp_path, "rnd", "random-nodes", 0.0, 0.0, 5.0, nr=0.15),
        write_run(tmp_path, "fro", "frontier-nodes", 0.0, 0.0, 5.0, nr=0.25),
    ]
    return dirs


def test_tables_carry_our_numbers_beside_the_papers(full):
    md = build_report(full, today="2025-01-02")
    assert "Date: 2025-01-02" in md
    row = line_of(md, "DIPP (hierarchical)", "`hier`", "0.807")
    assert "0.900 [0.85, 0.95]" in row and "0.600 [0.55, 0.65]" in row and "| 100 |" in row
    assert "0.476" in row and "1.08" in row
    row = line_of(md, "DIPP (fusion, α 0.5)")
    assert "`fus05`" in row and "0.700 [0.65, 0.75]" in row and "0.748" in row  # Stage 2 only run is not here
    assert "0.643" in line_of(md, "| FBE |", "`fbe`")
    assert line_of(md, "Oracle potential", "`oracle`").endswith("| — | — | — |")
    # Table II: alphas sorted, the paper's 0.3 shown though not run
    t2 = md.split("## Table II")[1].split("## Table III")[0]
    rows = [ln for ln in t2.splitlines() if ln.startswith("| 0.")]
    assert [r.split("|")[1].strip() for r in rows] == ["0.0", "0.3", "0.5", "0.7"]
    assert "not run" in rows[1] and "0.701" in rows[1]
    assert "`fus00`" in rows[0] and "0.750 [0.70, 0.80]" in rows[0] and "0.641" in rows[0]
    assert "s2only" not in t2
    # Table III
    t3 = md.split("## Table III")[1].split("## Node Recall")[0]
    assert "`fus05`" in line_of(t3, "Stage 1 + Stage 2") and "0.542" in line_of(t3, "Only Stage 2", "`s2only`")
    # Node Recall
    nr = md.split("## Node Recall")[1].split("## Per goal")[0]
    assert "0.700 [0.65, 0.75]" in line_of(nr, "DIPP") and "0.61" in line_of(nr, "DIPP")
    assert "0.150" in line_of(nr, "Random nodes") and "0.11" in line_of(nr, "Random nodes")
    assert "0.250" in line_of(nr, "Frontier nodes") and "0.22" in line_of(nr, "Frontier nodes")
    # per category: goal order, FBE missing tv
    pc = md.split("## Per goal category")[1].split("## Claims")[0]
    assert pc.index("| chair |") < pc.index("| tv |")
    assert line_of(pc, "| chair |") == "| chair | 0.900 | 0.500 | 10 | 0.700 | 0.300 | 10 |"
    assert line_of(pc, "| tv |") == "| tv | 0.400 | 0.200 | 5 | — | — | 0 |"


def test_claims_met_and_not_met(full):
    runs = [load_run(d) for d in full]
    cl = {c.text: c for c in claims(classify(runs))}
    order = cl["SR: hierarchical > fusion (α 0.5) > fusion α 0.0"]
    assert order.verdict == "NOT met"  # fusion fails 5 episodes α 0.0 wins, and wins none it fails
    assert "hier − fusion +20.0 [" in order.note and "fusion − α 0.0 -5.0 [" in order.note
    assert "100 shared" in order.note
    assert order.ours == "hier 0.900, fusion 0.700, α 0.0 0.750"
    for text in ("SR: every DIPP planner > FBE", "SPL: every DIPP planner > FBE", "SR: Stage 1+2 > Only Stage 2",
                 "NR: DIPP > frontier nodes > random nodes", "target: hier − FBE ≥ +16 SR points",
                 "target: hier − FBE ≥ +19 SPL points", "target: hier − fusion ≥ +6 SR points"):
        assert cl[text].verdict == "met", text
    assert cl["SR: every DIPP planner > FBE"].ours == "hier 0.900, fusion 0.700, FBE 0.600"
    assert cl["target: hier − FBE ≥ +16 SR points"].note.startswith("hier − FBE +30.0 [")
    nr = cl["target: DIPP Node Recall ≥ 0.61"]
    assert nr.verdict == "met" and nr.note == "DIPP [0.65, 0.75]"
    md = build_report(full)
    assert "**NOT met**" in line_of(md, "SR: hierarchical > fusion")
    assert "9 met, 0 not shown, 1 NOT met, 0 not checked" in md


def test_a_target_the_interval_straddles_is_not_shown(tmp_path):
    """On 12 episodes a lead of 33 points is not shown to reach 16, nor shown to miss it."""
    d = [write_run(tmp_path, "hier", "dipp-hier", 10 / 12, 0.5, 1.0, n=12, nr=0.7),
         write_run(tmp_path, "fbe", "fbe", 6 / 12, 0.3, 1.5, n=12)]
    cl = {c.text: c for c in claims(classify([load_run(x) for x in d]))}
    gap = cl["target: hier − FBE ≥ +16 SR points"]
    assert gap.verdict == "not shown" and gap.note.startswith("hier − FBE +33.3 [") and "12 shared" in gap.note
    lo, hi = (float(x) for x in gap.note.split("[")[1].split("]")[0].split(","))
    assert lo < 16 < hi
    nr = cl["target: DIPP Node Recall ≥ 0.61"]  # its own interval [0.65, 0.75] lies above the target
    assert nr.verdict == "met"
    md = build_report(d)
    assert "| target: hier − FBE ≥ +16 SR points | hier 0.833, FBE 0.500 | not shown |" in md


def test_gap_target_not_met_and_missing_runs(tmp_path):
    d = [write_run(tmp_path, "hier", "dipp-hier", 0.65, 0.40, 1.0, nr=0.5),
         write_run(tmp_path, "fbe", "fbe", 0.60, 0.30, 1.5)]
    cl = {c.text: c for c in claims(classify([load_run(x) for x in d]))}
    assert cl["target: hier − FBE ≥ +16 SR points"].verdict == "NOT met"  # +5 [+1, +10]: below 16
    assert cl["target: DIPP Node Recall ≥ 0.61"].verdict == "NOT met"  # [0.45, 0.55]
    assert cl["SR: hierarchical > fusion (α 0.5) > fusion α 0.0"].verdict == "not checked"
    md = build_report(d)
    assert "No runs for Table II" in md and "No runs for Table III" in md
    assert line_of(md, "SR: Stage 1+2 > Only Stage 2").split(" | ")[1:3] == [
        "not run: fusion at α 0.5 on a Stage 1 + Stage 2 model (Table III), fusion at α 0.5 on an Only Stage 2 "
        "model (Table III)", "not checked"]
    assert "not run: DIPP fusion at α 0.5 (Table I), DIPP fusion at α 0.0 (Table II)" in md
    assert "not run" in line_of(md, "DIPP (fusion, α 0.5)")
    only = build_report([write_run(tmp_path, "o", "oracle-potential", 1.0, 0.9, 0.0)])
    assert "No runs for Node Recall" in only and "No per-category results" in only
    assert "No pairs of runs to compare" in only


def test_runs_without_shared_episodes_leave_their_claims_unchecked(tmp_path):
    hier = write_run(tmp_path, "hier", "dipp-hier", 0.9, 0.6, 1.0, nr=0.7)
    fbe = write_run(tmp_path, "fbe", "fbe", 0.5, 0.3, 1.5)
    # the same episode ids in other scenes are other episodes
    write_episodes(fbe, [dict(r, scene="elsewhere") for r in nested_episodes(100, 0.5, 0.3)])
    summary_only = write_run(tmp_path, "fbe-old", "fbe", 0.5, 0.3, 1.5, episodes=False)
    for other in (fbe, summary_only):
        cl = {c.text: c for c in claims(classify([load_run(hier), load_run(other)]))}
        gap = cl["target: hier − FBE ≥ +16 SR points"]
        assert gap.verdict == "not checked" and gap.note == "no shared episodes with sr in both: hier/FBE"
    md = build_report([hier, fbe])
    assert line_of(md, "| `hier` | `fbe` |") == "| `hier` | `fbe` | 0 | — | — |"
    assert "1 met, 0 not shown, 0 NOT met, 9 not checked" in md  # the Node Recall target reads hier alone


def test_partial_and_errors_are_marked(tmp_path):
    d = write_run(tmp_path, "p", "fbe", 0.5, 0.3, 1.0, n=40, complete=False, n_errors=2, n_total=100)
    md = build_report([d])
    assert "40 (partial, 40 of 100), 2 errors" in line_of(md, "| FBE |")
    d2 = write_run(tmp_path, "q", "fbe", 0.5, 0.3, 1.0, n=40, complete=False)
    assert "40 (partial, 40 of ?)" in build_report([d2])


def test_recompute_from_episodes_jsonl(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    eps = [{"id": str(i), "scene": "s", "category": "chair" if i < 3 else "bed", "success": i % 2 == 0,
            "spl": 0.5 if i % 2 == 0 else 0.0, "dts": 0.0 if i % 2 == 0 else 2.0, "node_recall": 0.4 + 0.1 * i,
            "agent": "dipp-hier", "settings": {"agent": "dipp-hier", "model": {"curriculum": "stage1+2"}}}
           for i in range(4)]
    # an episode whose agent raised, as dipp eval records it: a failure, measured where it stood
    eps.append({"id": "4", "scene": "s", "category": "bed", "success": False, "spl": 0.0, "dts": 3.0,
                "node_recall": None, "error": "boom", "agent": "dipp-hier"})
    eps.append(dict(eps[0], spl=0.9))  # a second record of episode 0 (a resumed run): the first counts
    (d / "episodes.jsonl").write_text("\n".join(json.dumps(e) for e in eps) + "\n")
    r = load_run(d, seed=3)
    assert r.source == "episodes.jsonl" and r.n == 5 and r.n_errors == 1
    assert r.sr == pytest.approx(0.4) and r.spl == pytest.approx(0.2) and r.dts == pytest.approx(1.4)
    assert r.node_recall == pytest.approx(0.55)
    lo, hi = r.ci["sr"]
    assert 0.0 <= lo <= 0.4 <= hi <= 1.0
    assert r.per_category["chair"].n == 3 and r.per_category["chair"].sr == pytest.approx(2 / 3)
    assert load_run(d, seed=3).ci == r.ci  # seeded
    md = build_report([d])
    assert "recomputed from episodes.jsonl" in md and "5, 1 error |" in md


def test_a_folder_reads_the_same_with_and_without_its_summary(tmp_path):
    """One summary: the report's recomputation is dipp eval's summarize, crashed episodes and seeds alike."""
    from dipp.eval.runner import summarize

    eps = [{"id": f"e{i}", "scene": "s", "category": ("chair", "bed", "tv")[i % 3], "success": i % 3 != 1,
            "spl": 0.1 * (i % 7) if i % 3 != 1 else 0.0, "dts": 0.0 if i % 3 != 1 else 1.5 + i / 10,
            "node_recall": None if i % 5 == 0 else 0.3 + i / 50, "error": "boom" if i == 4 else None,
            "agent": "fbe", "settings": {"agent": "fbe", "seed": 0}} for i in range(17)]
    both, only_jsonl = tmp_path / "both", tmp_path / "jsonl"
    for d in (both, only_jsonl):
        d.mkdir()
        (d / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in eps))
    summary = summarize(eps, total=len(eps), seed=0, agent="fbe", settings=eps[0]["settings"])
    (both / "summary.json").write_text(json.dumps(summary))
    a, b = load_run(both), load_run(only_jsonl)
    assert (a.source, b.source) == ("summary.json", "episodes.jsonl")
    for field in ("sr", "spl", "dts", "node_recall", "n", "n_errors", "ci", "per_category"):
        assert getattr(a, field) == getattr(b, field), field
    assert a.n == 17 and a.n_errors == 1


def test_bad_inputs_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="not an evaluation folder"):
        build_report([tmp_path / "nothing"])
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "summary.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"bad/summary.json: not valid JSON"):
        load_run(bad)
    (bad / "summary.json").write_text(json.dumps({"agent": "fbe", "sr": 0.5, "spl": 0.1, "n": 3}))
    with pytest.raises(ValueError, match="missing or null 'dts'"):
        load_run(bad)
    s = tmp_path / "s.json"
    s.write_text(json.dumps({"rows": [{"sampler": "ddpm", "steps": 5, "node_recall": 0.3}]}))
    with pytest.raises(ValueError, match=r"s.json: rows\[0\]"):
        load_sampling(s)


def sampling_file(path):
    rows = [{"sampler": s, "steps": k, "s_per_decision": t, "node_recall": nr, "precision": 0.5,
             "peaks_per_map": 7.0, "gt_nodes_per_map": 6.0, "nr_vs_ddpm500": nr / 0.7, "speedup_vs_ddpm500": 20 / t}
            for s, k, t, nr in (("ddpm", 500, 20.0, 0.70), ("ddpm", 50, 2.0, 0.5), ("ddim", 20, 0.8, 0.66),
                                ("dpm++", 10, 0.4, 0.69))]
    path.write_text(json.dumps({"label": "test", "rows": rows}))
    return path


def test_sampling_table_and_figure(tmp_path, full):
    s = sampling_file(tmp_path / "sampling.json")
    md = build_report(full[:1], sampling=s, figure_dir=tmp_path / "fig")
    row = line_of(md, "| dpm++ | 10 |")
    assert "0.400" in row and "0.690" in row and "50.0" in row
    png = tmp_path / "fig" / "sampler_tradeoff.png"
    assert png.read_bytes()[:8] == PNG
    assert "](sampler_tradeoff.png)" in md
    assert "No figure" in build_report(full[:1], sampling=s)


def test_cli_report_writes_markdown_and_figure(tmp_path, full):
    s = sampling_file(tmp_path / "sampling.json")
    out = tmp_path / "rep" / "report.md"
    r = CliRunner().invoke(app, ["report", *map(str, full), "--sampling", str(s), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "## Table I" in r.output and out.read_text().startswith("# DIPP evaluation report")
    assert (out.parent / "sampler_tradeoff.png").read_bytes()[:8] == PNG
    assert "](sampler_tradeoff.png)" in out.read_text()


def test_cli_bad_dir_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["dipp", "report", str(tmp_path / "missing")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err


def quality_file(path, kind="diffusion", off=0.30, corr=0.9, data="ds"):
    setting = {"checkpoint": f"runs/{kind}/checkpoints/stage2-step00000100", "kind": kind, "data": data,
               "sampler": None if kind == "regression" else "ddim", "steps": None if kind == "regression" else 1,
               "guidance": 1.0, "samples": 1, "seed": 0, "threads": 1}
    refs = {"chance": {"goal_hit": 0.07, "goal_hit_on_map": 0.08, "goal_hit_off_map": 0.05},
            "hand_rule": {"goal_hit": 0.60, "goal_hit_on_map": 0.80, "goal_hit_off_map": 0.05}}
    d = {"pairs": 200, "goal_hit": 0.6, "goal_hit_on_map": 0.85, "goal_hit_off_map": off, "corr_topo": corr,
         "corr_nav": 0.8, "node_recall": 0.8, "node_precision": 0.7, "peaks_per_map": 9.0,
         "seconds_per_decision": 0.1, "on_map_fraction": 0.75, "references": refs, "setting": setting}
    path.write_text(json.dumps(d))
    return path


def test_quality_table_with_references_and_targets(tmp_path, full):
    diff = quality_file(tmp_path / "diff.json")
    reg = quality_file(tmp_path / "reg.json", kind="regression", off=0.10)
    md = build_report(full[:1], quality=[diff, reg])
    assert "| `diffusion` (ddim 1, w 1.0) | `ds` | 200 | 0.600 | 0.850 | 0.300 |" in md
    assert "| `regression` (regression, one pass) | `ds` | 200 | 0.600 | 0.850 | 0.100 |" in md
    assert md.count("| hand rule |") == 1  # one reference block per set of pairs
    assert "goal hit off the map >= 0.25: **met** (0.300 vs 0.250)" in md
    assert "goal hit off the map >= 4x its chance: **met** (0.300 vs 0.200)" in md
    assert "U_nav correlation >= 0.85: **NOT met** (0.800 vs 0.850)" in md
    assert "goal hit on the map >= the hand rule's: **met**" in md
    assert md.count("Targets for") == 1  # the regression twin is a reference, not held to the targets
    low = quality_file(tmp_path / "low.json", off=0.15, data="other")
    md = build_report(full[:1], quality=[low])
    assert "goal hit off the map >= 0.25: **NOT met** (0.150 vs 0.250)" in md
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"pairs": 3}))
    with pytest.raises(ValueError, match="not a 'dipp model quality' file"):
        build_report(full[:1], quality=[bad])


def test_quality_files_with_the_node_sweep_and_the_goal_ranking(tmp_path, full):
    q = quality_file(tmp_path / "new.json")
    d = json.loads(q.read_text())
    d["goal_auc_off_map"] = 0.61
    d["node_recall_at_precision"] = {"min_precision": 0.6, "threshold": 0.3, "node_recall": 0.72,
                                     "node_precision": 0.64}
    d["references"]["near_seen"] = {"goal_auc_off_map": 0.58, "pairs": 200}
    d["references"]["target_field"] = {"node_recall_at_precision": {"min_precision": 0.6, "threshold": 0.1,
                                                                     "node_recall": 0.97, "node_precision": 0.9}}
    q.write_text(json.dumps(d))
    md = build_report(full[:1], quality=[q])
    assert "| `diffusion` (ddim 1, w 1.0) | `ds` | 0.610 | 0.580 | 0.720 | 0.640 | 0.3 | 0.970 at 0.900 |" in md
    # the claim reads the sweep (0.72 at height 0.3), not the fixed-height figure (0.8 at 0.7)
    assert ("Node Recall >= 0.75 at precision >= 0.6 (the best peak height): **NOT met** (0.720 at 0.640, "
            "peaks >= 0.3)") in md
    d["node_recall_at_precision"].update(threshold=None, node_recall=None, node_precision=None)
    q.write_text(json.dumps(d))
    assert "no peak height reaches that precision" in build_report(full[:1], quality=[q])
    old = build_report(full[:1], quality=[quality_file(tmp_path / "old.json")])
    assert "goal ranking off map" not in old and "Node Recall >= 0.75 at precision >= 0.6: **met**" in old


def test_a_quality_file_of_training_pairs_is_labelled_so_and_not_held_to_the_targets(tmp_path, full):
    val = quality_file(tmp_path / "val.json")
    train = quality_file(tmp_path / "train.json", off=0.4)
    d = json.loads(train.read_text())
    d["setting"]["split"] = "train"
    train.write_text(json.dumps(d))
    md = build_report(full[:1], quality=[val, train])
    assert "| `diffusion` (ddim 1, w 1.0) | `ds` train pairs | 200 | 0.600 | 0.850 | 0.400 |" in md
    assert md.count("| hand rule |") == 2  # the training pairs are other pairs: their own references
    assert md.count("Targets for") == 1 and "Targets for `diffusion` (ddim 1, w 1.0) on `ds`:" in md


def test_the_room_references_are_rows_of_their_own_once_per_set_of_pairs(tmp_path, full):
    files = []
    for name in ("a", "b"):
        q = quality_file(tmp_path / f"{name}.json")
        d = json.loads(q.read_text())
        d["goal_auc_off_map"] = 0.55
        d["references"]["room_type"] = {"goal_hit_off_map": 0.22, "goal_auc_off_map": 0.77}
        d["references"]["goal_room"] = {"goal_hit_off_map": 0.24}
        if name == "b":  # a shipped checkpoint is named by itself, not by the folder above it
            d["setting"]["checkpoint"] = "src/dipp/assets/checkpoints/topodiff-cpu"
        q.write_text(json.dumps(d))
        files.append(q)
    md = build_report(full[:1], quality=files)
    assert md.count("| room types known (privileged) | `ds` | 200 |  |  | 0.220 |") == 1
    assert md.count("| goal's room known (privileged) | `ds` | 200 |  |  | 0.240 |") == 1
    assert md.count("| room types known (privileged) | `ds` | 0.770 |") == 1  # the ranking table
    assert "| `topodiff-cpu` (ddim 1, w 1.0) |" in md and "`assets`" not in md
    plain = quality_file(tmp_path / "plain.json")
    assert "privileged" not in build_report(full[:1], quality=[plain])
    md = build_report(full[:1], quality=[plain, files[0]])  # the first file of these pairs was scored without
    assert md.count("| room types known (privileged) | `ds` | 200 |  |  | 0.220 |") == 1


def test_cli_report_reads_quality_files(tmp_path, full):
    q = quality_file(tmp_path / "q.json")
    r = CliRunner().invoke(app, ["report", str(full[0]), "--quality", str(q)])
    assert r.exit_code == 0, r.output
    assert "## Model quality" in r.output


def test_a_stage2_only_model_is_the_main_one_when_the_hierarchical_runs_use_it(tmp_path):
    s2 = {"curriculum": "stage2-only", "checkpoint": "new"}
    dirs = [write_run(tmp_path, "hier", "dipp-hier", 0.95, 0.55, 0.2, nr=0.4, **s2),
            write_run(tmp_path, "fus", "dipp-fusion", 0.97, 0.56, 0.1, alpha=0.5, **s2),
            write_run(tmp_path, "old", "dipp-fusion", 0.90, 0.50, 0.3, alpha=0.5, checkpoint="old"),
            write_run(tmp_path, "fbe", "fbe", 0.95, 0.51, 0.15)]
    md = build_report(dirs, today="2025-01-02")
    assert "`fus`" in line_of(md, "DIPP (fusion, α 0.5)", "0.748")  # Table I: the hierarchical runs' model
    assert "`old`" not in md.split("## Table I")[1].split("## Table II")[0]
    assert "missing: hier" not in line_of(md, "SPL: every DIPP planner > FBE")


def test_the_same_weights_from_another_checkout_are_the_model_of_table_one(tmp_path):
    ck = "src/dipp/assets/checkpoints/topodiff-cpu"
    dirs = [write_run(tmp_path, "hier", "dipp-hier", 0.95, 0.55, 0.2, nr=0.4, checkpoint=f"/work/wt-eval/{ck}"),
            write_run(tmp_path, "fus", "dipp-fusion", 0.97, 0.56, 0.1, alpha=0.5, checkpoint=f"/work/main/{ck}"),
            write_run(tmp_path, "fbe", "fbe", 0.95, 0.51, 0.15)]
    assert "`fus`" in line_of(build_report(dirs, today="2025-01-02"), "DIPP (fusion, α 0.5)", "0.748")
    other = json.loads((dirs[1] / "summary.json").read_text())
    other["settings"]["model"]["step"] = 8000  # the same folder name, other weights
    (dirs[1] / "summary.json").write_text(json.dumps(other))
    assert "`fus`" not in build_report(dirs, today="2025-01-02").split("## Table I")[1].split("## Table II")[0]


def test_the_stalls_table_counts_runs_out_of_steps_and_long_blocked_runs(tmp_path):
    d = write_run(tmp_path, "fbe", "fbe", 0.5, 0.3, 1.0, n=3)
    recs = [{"id": "a", "success": True, "called_stop": True, "steps": 80, "longest_blocked_run": 3,
             "targets_given_up": 1, "oscillations": 0, "settings": {"max_steps": 500}},
            {"id": "b", "success": False, "called_stop": False, "steps": 500, "longest_blocked_run": 12,
             "targets_given_up": 4, "oscillations": 1, "settings": {"max_steps": 500}},
            {"id": "c", "success": False, "called_stop": True, "steps": 120, "longest_blocked_run": 0,
             "targets_given_up": 0, "oscillations": 0, "settings": {"max_steps": 500}}]
    write_episodes(d, [dict(r, scene="s", spl=0.5 if r["success"] else 0.0, dts=0.0) for r in recs])
    old = write_run(tmp_path, "old", "fbe", 0.5, 0.3, 1.0, n=1)  # recorded before the diagnostics
    write_episodes(old, [{"id": "a", "scene": "s", "success": True, "spl": 0.4, "dts": 0.0, "steps": 9}])
    md = build_report([d, old])
    assert line_of(md, "| `fbe` | fbe | 3 |").split("|")[4:9] == [" 1 ", " 12 ", " 1 ", " 1.67 ", " 1 "]
    assert "| `old` | fbe | 1 |" not in md.split("## How the agents move")[1]
    assert "## How the agents move" not in build_report([old])


def test_a_run_with_the_papers_planner_is_its_own_row(tmp_path):
    ours = write_run(tmp_path, "hier", "dipp-hier", 0.95, 0.57, 0.2, nr=0.4, shortcut=True)
    paper = write_run(tmp_path, "paper", "dipp-hier", 0.93, 0.55, 0.3, nr=0.4)
    s = json.loads((paper / "summary.json").read_text())
    s["settings"].update(shortcut=False, frontier_fallback=False)
    (paper / "summary.json").write_text(json.dumps(s))
    md = build_report([ours, paper])
    assert "`paper`" in line_of(md, "DIPP (hierarchical) (the paper's planner)")
    assert "the paper's planner" not in line_of(md, "| DIPP (hierarchical) |", "`hier`")


def test_the_paired_differences_table(full):
    md = build_report(full)
    section = md.split("## Paired differences (the same episodes)")[1].split("## Claims")[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| `")]
    # each run against FBE, in the order given, then the pairs the claims compare that are not yet there
    assert [tuple(c.strip(" `") for c in r.split("|")[1:3]) for r in rows] == [
        ("hier", "fbe"), ("fus05", "fbe"), ("fus00", "fbe"), ("fus07", "fbe"), ("s2only", "fbe"), ("oracle", "fbe"),
        ("rnd", "fbe"), ("fro", "fbe"), ("hier", "fus05"), ("fus05", "fus00"), ("fus05", "s2only")]
    hier_fbe = rows[0].split(" | ")
    assert hier_fbe[2] == "100" and hier_fbe[3].startswith("+30.0 [+") and hier_fbe[4].startswith("+30.0 [+")
    assert rows[9].split(" | ")[3].startswith("-5.0 [-")  # fusion below α 0.0 on 5 episodes, above on none
    assert build_report(full) == md  # the bootstrap is seeded
    assert build_report(full, seed=1) != md


def test_a_paired_difference_reads_only_the_shared_episodes(tmp_path):
    a = write_run(tmp_path, "a", "dipp-hier", 0.9, 0.6, 1.0)
    b = write_run(tmp_path, "b", "fbe", 0.4, 0.2, 1.0)
    # b ran the first 50 of a's episodes (succeeding on 40 of them) and 20 a did not run, all successes
    extra = [dict(r, id=f"x{i}", success=True, spl=1.0) for i, r in enumerate(nested_episodes(20, 1.0, 1.0))]
    write_episodes(b, nested_episodes(100, 0.4, 0.2)[:50] + extra)
    ra, rb = load_run(a), load_run(b)
    d = paired_difference(ra, rb, "sr")
    assert d.n == 50 and d.diff == pytest.approx(10 / 50)  # a succeeds on all 50, b on 40
    assert 0.0 < d.lo < d.diff < d.hi
    back = paired_difference(rb, ra, "sr")
    assert (back.n, back.diff) == (50, pytest.approx(-d.diff)) and (back.lo, back.hi) == pytest.approx((-d.hi, -d.lo))
    assert paired_difference(ra, rb, "node_recall").n == 0  # neither recorded Node Recall
    md = build_report([a, b])
    assert line_of(md, "| `a` | `b` |").split(" | ")[2] == "50"


def test_labels_and_claims_name_a_run_alike(tmp_path):
    """An Only Stage 2 model is called so in Table I, in the folder list and in the claims; a Table III
    claim that lacks its runs names the rows it needs in Table III's words."""
    s2 = {"curriculum": "stage2-only", "checkpoint": "shipped"}
    dirs = [write_run(tmp_path, "hier", "dipp-hier", 0.7, 0.3, 2.0, nr=0.6, **s2),
            write_run(tmp_path, "regress", "dipp-regress", 0.7, 0.3, 2.0, **s2),
            write_run(tmp_path, "fbe", "fbe", 0.6, 0.25, 2.5)]
    md = build_report(dirs)
    assert "`hier`" in line_of(md, "| DIPP (hierarchical) (Only Stage 2) |")
    assert "`regress`" in line_of(md, "| Regression twin (hierarchical) (Only Stage 2) |")
    assert "Only Stage 2, step 9000" in line_of(md, "| `", "hier` | dipp-hier |")
    assert "stage2-only" not in md  # the recorded key never stands in for the name
    assert "not run: fusion at α 0.5 on a Stage 1 + Stage 2 model (Table III), fusion at α 0.5 on an Only Stage 2 " \
           "model (Table III) | not checked" in line_of(md, "SPL: Stage 1+2 > Only Stage 2")
    fusion = write_run(tmp_path, "fusion", "dipp-fusion", 0.65, 0.3, 2.0, alpha=0.5, **s2)
    md = build_report([*dirs, fusion])
    assert "`fusion`" in line_of(md, "| DIPP (fusion, α 0.5) (Only Stage 2) |")
    assert line_of(md, "SR: Stage 1+2 > Only Stage 2").split(" | ")[1] == \
        "not run: fusion at α 0.5 on a Stage 1 + Stage 2 model (Table III)"


def test_an_interval_reads_met_not_shown_or_not_met():
    assert interval_verdict(0.01, 0.05) == "met"
    assert interval_verdict(0.0, 0.05) == "not shown"  # touching zero is not above it
    assert interval_verdict(-0.01, 0.05) == "not shown"
    assert interval_verdict(-0.05, -0.01) == "NOT met"
    assert interval_verdict(0.10, 0.20, 0.16) == "not shown"  # above zero, but not above the margin
    assert interval_verdict(0.17, 0.20, 0.16) == "met"
    assert interval_verdict(0.02, 0.12, 0.16) == "NOT met"

import json
import subprocess
import sys

from typer.testing import CliRunner

from dipp.cli import app

runner = CliRunner()


def test_scenes_episodes_show_and_stats(tmp_path):
    scenes = tmp_path / "scenes"
    r = runner.invoke(app, ["scenes", "generate", "--out", str(scenes), "--count", "2", "--seed", "3"])
    assert r.exit_code == 0, r.output
    files = sorted(scenes.glob("*.json"))
    assert [f.name for f in files] == ["proc-s3-00000.json", "proc-s3-00001.json"]
    r = runner.invoke(app, ["scenes", "stats", str(scenes)])
    assert r.exit_code == 0 and "2 houses" in r.output and "toilet" in r.output
    eps = tmp_path / "val.json.gz"
    r = runner.invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(eps), "--per-scene", "2"])
    assert r.exit_code == 0, r.output
    png = tmp_path / "s.png"
    r = runner.invoke(app, ["scenes", "show", str(files[0]), "--out", str(png), "--episodes", str(eps), "--nodes"])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_scene_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "dipp-scene/1", "name": "x", "rooms": [
        {"id": "a", "type": "garage", "polygon": [[0, 0], [1, 0], [1, 1]]}]}))
    p = subprocess.run([sys.executable, "-m", "dipp.cli", "scenes", "show", str(bad), "--out",
                        str(tmp_path / "o.png")], capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert f"{bad}: rooms[0].type: unknown room type 'garage'" in p.stderr


def test_dataset_build_show_and_rerun(tmp_path):
    scenes = tmp_path / "scenes"
    r = runner.invoke(app, ["scenes", "generate", "--out", str(scenes), "--count", "2", "--seed", "4"])
    assert r.exit_code == 0
    ds = tmp_path / "ds"
    r = runner.invoke(app, ["dataset", "build", "--scenes", str(scenes), "--out", str(ds), "--samples", "24"])
    assert r.exit_code == 0, r.output
    assert (ds / "manifest.json").exists() and "pairs" in r.output
    r = runner.invoke(app, ["dataset", "show", str(ds), "--out", str(tmp_path / "d.png"), "--n", "2"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["dataset", "build", "--scenes", str(scenes), "--out", str(ds), "--samples", "24"])
    assert r.exit_code == 0 and "reused" in r.output  # a rerun builds nothing new

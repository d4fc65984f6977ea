import json
import subprocess
import sys

import pytest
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


def test_bare_ray_is_a_local_ray_and_without_ray_installed_one_line_says_how(tmp_path, monkeypatch, capsys):
    from dipp.cli import RAY_LOCAL, bare_ray, main

    assert bare_ray(["eval", "--ray"]) == ["eval", "--ray", RAY_LOCAL]
    assert bare_ray(["eval", "--ray", "--agent", "fbe"]) == ["eval", "--ray", RAY_LOCAL, "--agent", "fbe"]
    assert bare_ray(["eval", "--ray", "auto", "--ray-shared-fs"]) == ["eval", "--ray", "auto", "--ray-shared-fs"]
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    monkeypatch.setattr(sys, "argv", ["dipp", "dataset", "build", "--scenes", str(tmp_path), "--out",
                                      str(tmp_path / "ds"), "--samples", "4", "--ray"])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --ray needs Ray, which is not installed here: pip install -e '.[ray]'"
    assert not (tmp_path / "ds").exists()  # refused before any work


def _commands(group, path=()):
    for name, cmd in group.commands.items():
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*path, name))
        else:
            yield (*path, name), cmd


def test_every_help_prints_its_brackets_and_no_flag_shows_a_type():
    """A help string's brackets (pip install -e '.[ray]') print as written, not eaten as markup,
    and a flag, which takes no value, shows no type label."""
    import re

    import typer

    def squeeze(text):  # the help is wrapped to the terminal: compare without the whitespace
        return "".join(text.split())

    checked = 0
    for path, cmd in _commands(typer.main.get_command(app)):
        r = runner.invoke(app, [*path, "--help"])
        assert r.exit_code == 0, (path, r.output)
        out = squeeze(r.output)
        texts = [cmd.help or "", *(p.help or "" for p in cmd.params)]
        for bracket in re.findall(r"\[[^\]]*\]", " ".join(texts)):
            assert squeeze(bracket) in out, (path, bracket)
            checked += 1
        for flag in (p for p in cmd.params if getattr(p, "is_flag", False)):
            line = next(ln for ln in r.output.splitlines() if ln.strip().startswith(flag.opts[0]))
            assert "<" not in line.split("  ")[0], (path, line)
    assert checked >= 1  # the --ray help's [ray] at least

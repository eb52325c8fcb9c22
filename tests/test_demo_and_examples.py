from __future__ import annotations

import re
import runpy
import shlex
import sys
from pathlib import Path

import pytest

from pbrl_gym import demo
from pbrl_gym.cli import main


def test_demo_runs_with_a_tiny_budget_and_prints_its_figures(capsys, tmp_path):
    rc = main(
        [
            "demo",
            "--env",
            "Hopper-v5",
            "--labels",
            "6",
            "--rounds",
            "2",
            "--steps-per-round",
            "150",
            "--segment-length",
            "10",
            "--reward-updates",
            "3",
            "--store",
            str(tmp_path / "p.sqlite"),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    m = re.search(r"preference accuracy=([0-9.]+) pearson\(learned, true\)=(-?[0-9.]+)", out)
    assert m, out
    assert 0.0 <= float(m.group(1)) <= 1.0 and -1.0 <= float(m.group(2)) <= 1.0
    assert "labels=   6" in out
    assert (tmp_path / "p.sqlite").exists()
    assert callable(demo.run)


def test_sb3_example_runs_with_a_tiny_budget(monkeypatch, capsys):
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "sb3_sac_preferences.py",
            "--steps",
            "300",
            "--feedback-every",
            "100",
            "--labels",
            "20",
            "--eval-episodes",
            "1",
        ],
    )
    runpy.run_path("examples/sb3_sac_preferences.py", run_name="__main__")
    assert "labels used: 20" in capsys.readouterr().out


@pytest.mark.slow
def test_sb3_sac_learns_pendulum_from_preferences():
    mod = runpy.run_path("examples/sb3_sac_preferences.py")
    mean = mod["main"](["--steps", "8000", "--feedback-every", "500", "--labels", "100"])
    assert mean > -600  # a random policy scores about -1200


def test_cleanrl_style_loop_runs_with_a_tiny_budget(capsys):
    mod = runpy.run_path("examples/cleanrl_style_loop.py")
    last = mod["main"]([
        "--episodes", "10", "--labels", "10", "--queries", "5", "--updates-per-round", "1"
    ])  # fmt: skip
    out = capsys.readouterr().out
    assert "labels used: 10;" in out  # a round of 5 after each of the two updates
    assert 8.0 <= last <= 500.0  # CartPole-v1 episode lengths


@pytest.mark.slow
def test_cleanrl_style_loop_learns_cartpole_from_preferences():
    mod = runpy.run_path("examples/cleanrl_style_loop.py")
    last = mod["main"](["--episodes", "400", "--seed", "0"])
    assert last > 100  # random actions keep the pole up for about 22 steps


def test_torchrl_example_runs_with_a_tiny_budget(capsys):
    pytest.importorskip("torchrl", reason="the torchrl extra: pip install -e '.[torchrl]'")
    mod = runpy.run_path("examples/torchrl_env.py")
    corr = mod["main"](["--steps", "400", "--feedback-every", "100", "--labels", "20"])
    out = capsys.readouterr().out
    assert "labels used: 20;" in out and "last rollout of 200 steps" in out
    assert -1.0 <= corr <= 1.0


@pytest.mark.slow
def test_torchrl_example_learns_a_reward_that_tracks_the_true_one():
    pytest.importorskip("torchrl")
    corr = runpy.run_path("examples/torchrl_env.py")["main"](["--steps", "2000"])
    assert corr > 0.6  # measured 0.89 at seed 0; an untrained ensemble is near 0


# ------------------------------------------------------------------ the docs' examples
DOCS = Path(__file__).resolve().parent.parent / "docs"
PAGES = sorted(p.name for p in DOCS.glob("*.md") if p.name != "results.md")


def _first_block(path: Path, lang: str) -> str | None:
    m = re.search(rf"```{lang}\n(.*?)```", path.read_text(encoding="utf-8"), re.S)
    return m.group(1) if m else None


def test_every_docs_page_opens_with_a_runnable_example():
    for name in PAGES:
        text = (DOCS / name).read_text(encoding="utf-8")
        fence = text.find("```")
        section = text.find("\n## ")
        assert fence != -1 and (section == -1 or fence < section), (
            f"docs/{name} should open with a code example, before its first section"
        )


@pytest.mark.parametrize("name", [p for p in PAGES if _first_block(DOCS / p, "python")])
def test_docs_first_python_example_runs(name, tmp_path, monkeypatch, capsys):
    """The first python block of each page, run as written in an empty folder."""
    if name == "suites.md":
        pytest.importorskip("metaworld", reason="the metaworld extra")
    monkeypatch.chdir(tmp_path)
    # Datasets a page writes (offline.md) go to an empty Minari folder, not the user's.
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    code = _first_block(DOCS / name, "python")
    exec(compile(code, f"docs/{name}", "exec"), {"__name__": "__docs__"})


@pytest.mark.slow
def test_readme_quick_start_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    readme = (DOCS.parent / "README.md").read_text(encoding="utf-8")
    quick, by_hand = re.findall(r"```python\n(.*?)```", readme, re.S)[:2]
    exec(compile(quick + by_hand, "README.md", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out.startswith("30 ")
    assert (tmp_path / "prefs.sqlite").exists()


@pytest.mark.slow
def test_cli_docs_first_commands_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for line in _first_block(DOCS / "cli.md", "bash").strip().splitlines():
        argv = shlex.split(line)
        assert argv[0] == "pbrl-gym"
        assert main(argv[1:]) == 0, line
    assert (tmp_path / "runs" / "quick" / "eval.json").exists()


@pytest.mark.parametrize("flag", ["--rounds", "--labels", "--steps-per-round",
                                  "--held-out-episodes"])  # fmt: skip
def test_demo_refuses_counts_below_one(flag, capsys):
    assert main(["demo", flag, "0"]) == 2
    assert f"pbrl-gym demo {flag}: expected >= 1; got 0" in capsys.readouterr().err

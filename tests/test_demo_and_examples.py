from __future__ import annotations

import re
import runpy
import sys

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

"""``benchmarks/bench_star_cheetah.py --report-only``: aggregation and the paired comparison."""

import json

import pytest

from benchmarks.bench_star_cheetah import main
from benchmarks.paired import sign_flip_p


def _fake_run(root, name: str, final: float, late: float) -> None:
    """A finished run's two result files, as ``pbrl-gym train`` writes them (no checkpoint)."""
    d = root / name
    d.mkdir(parents=True)
    (d / "eval.json").write_text(json.dumps({"eval/return_true": final, "steps": 1000}))
    rows = [{"event": "episode", "step": 500, "return_true": -1.0, "time": 1.0},
            {"event": "episode", "step": 950, "return_true": late, "time": 2.0}]  # fmt: skip
    (d / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def test_report_pairs_by_seed_with_the_exact_sign_flip_p(tmp_path, capsys):
    a = {0: 10.0, 1: 30.0, 2: 5.0, 3: 40.0}
    b = {0: 12.0, 2: 1.0, 3: 20.0}  # seed 1 missing: it is left out of the pairing
    for s, v in a.items():
        _fake_run(tmp_path, f"x-s{s}", v, v / 2)
    for s, v in b.items():
        _fake_run(tmp_path / "other", f"y-s{s}", v, v)
    assert main(["--report-only", "--algos", "x,y", "--seeds", "0,1,2,3", "--out", str(tmp_path),
                 "--also", f"y={tmp_path / 'other'}", "--pair", "x,y"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    final = [a[s] - b[s] for s in (0, 2, 3)]
    late = [a[s] / 2 - b[s] for s in (0, 2, 3)]
    assert f"| x - y | final true return | 3 | {sum(final) / 3:+.1f} | 2 |" in out
    assert f"{sign_flip_p(final):.4f} |" in out and f"{sign_flip_p(late):.4f} |" in out
    saved = json.loads((tmp_path / "summary.json").read_text())["results"]
    assert saved["x"]["seeds"] == [0, 1, 2, 3] and saved["y"]["seeds"] == [0, 2, 3]
    assert "Paired by seed" in (tmp_path / "table.md").read_text()


def test_pair_must_name_two_of_the_algos(tmp_path):
    with pytest.raises(SystemExit, match="--pair expects A,B"):
        main(["--report-only", "--algos", "x,y", "--out", str(tmp_path), "--pair", "x,z"])


def test_late_share_widens_the_late_training_window(tmp_path, capsys):
    # episodes end at steps 500 (return -1) and 950 (return 6): the last 10% holds only the
    # second, the last 60% both
    _fake_run(tmp_path, "x-s0", 1.0, 6.0)
    assert main(["--report-only", "--algos", "x", "--seeds", "0", "--out", str(tmp_path)]) == 0
    assert "last 10% of steps" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text())["results"]["x"]["train_late"] == [
        6.0
    ]
    args = ["--report-only", "--algos", "x", "--seeds", "0", "--out", str(tmp_path)]
    assert main([*args, "--late-share", "0.6"]) == 0
    assert "last 60% of steps" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text())["results"]["x"]["train_late"] == [
        2.5
    ]
    with pytest.raises(SystemExit):
        main([*args, "--late-share", "0"])

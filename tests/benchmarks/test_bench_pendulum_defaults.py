"""``benchmarks/bench_pendulum_defaults.py``: runs trained once, rows read back from the folders."""

import csv

from benchmarks.bench_pendulum_defaults import main


def test_trains_each_run_once_and_writes_one_row_per_run(tmp_path, capsys):
    runs, out = tmp_path / "runs", tmp_path / "rows.csv"
    argv = ["--algos", "pebble", "--seeds", "3", "--steps", "300", "--runs", str(runs),
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    (row,) = list(csv.DictReader(out.open()))
    assert row["algo"] == "pebble" and row["seed"] == "3" and row["steps"] == "300"
    assert int(row["labels"]) > 0 and -2000 < float(row["return_true"]) < 0
    stamp = (runs / "pebble-s3" / "eval.json").stat().st_mtime_ns
    assert main(argv) == 0  # the finished run is read, not trained again
    assert (runs / "pebble-s3" / "eval.json").stat().st_mtime_ns == stamp
    assert list(csv.DictReader(out.open())) == [row]
    assert '"algo": "pebble"' in capsys.readouterr().out

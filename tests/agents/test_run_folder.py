from __future__ import annotations

import pytest

from agents.common.run_folder import replace_earlier_run
from pbrl_gym.errors import ConfigError


def test_earlier_run_files_are_refused_or_removed_with_their_companions(tmp_path):
    for name in (
        "config.json",
        "prefs.sqlite",
        "prefs.sqlite-wal",
        "config.json.tmp",
        "config.json.bak",
        "notes.txt",
    ):
        (tmp_path / name).write_text("x")
    names = ("config.json", "prefs.sqlite", "eval.json")
    with pytest.raises(ConfigError, match=r"^found \['config.json', 'prefs.sqlite'\]$"):
        replace_earlier_run(tmp_path, names, False, lambda found: f"found {found}")
    assert (tmp_path / "config.json").exists()  # refused: nothing removed
    found = replace_earlier_run(tmp_path, names, True, lambda found: "unused")
    assert found == ["config.json", "prefs.sqlite"]
    # -wal and .tmp went too; the user's .bak copy stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json.bak", "notes.txt"]
    assert replace_earlier_run(tmp_path / "[odd]", names, False, str) == []

"""pyproject.toml: `[all]` holds every extra, and docs/dependencies.md explains every extra."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
EXTRAS = PROJECT["optional-dependencies"]


def test_all_is_the_union_of_the_other_extras():
    union = {req for name, reqs in EXTRAS.items() if name != "all" for req in reqs}
    assert set(EXTRAS["all"]) == union


def test_every_extra_has_a_row_in_the_dependencies_page():
    page = (ROOT / "docs" / "dependencies.md").read_text(encoding="utf-8")
    missing = [name for name in EXTRAS if name != "all" and f"| `{name}` |" not in page]
    assert not missing, f"docs/dependencies.md has no row for the extras {missing}"

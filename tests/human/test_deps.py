import sys

import numpy as np
import pytest

from pbrl_gym.human import LabelQueue, LabelServer
from pbrl_gym.human._deps import web_module
from pbrl_gym.human.video import encode_mp4


def test_a_web_module_that_is_there_is_returned():
    assert web_module("json", "x").__name__ == "json"


@pytest.mark.parametrize("missing", ["uvicorn", "fastapi"])
def test_the_page_without_the_web_extra_says_how_to_install_it(tmp_path, monkeypatch, missing):
    monkeypatch.setitem(sys.modules, missing, None)  # import of it fails
    server = LabelServer(LabelQueue(tmp_path / "q.sqlite"), tmp_path / "clips")
    with pytest.raises(ImportError, match=rf"the labelling page needs {missing}, which could "
                       r"not be imported .*pip install -e '\.\[web\]'"):  # fmt: skip
        server.start()


def test_clips_without_pyav_say_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "av", None)
    with pytest.raises(ImportError, match=r"encode_mp4 .* needs av.*pip install -e '\.\[web\]'"):
        encode_mp4(np.zeros((2, 8, 8, 3), np.uint8), tmp_path / "a.mp4", 20.0)

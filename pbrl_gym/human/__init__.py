"""Human preference labels through a local web page (the ``web`` extra:
``pip install -e '.[web]'`` in the checkout).

* :class:`WebTeacher`: a :class:`~pbrl_gym.Teacher` that queues each round's pairs for people;
* :mod:`.queue`: the SQLite queue of pairs, assignments and answers;
* :mod:`.replay`: per-step state recording and replay through a renderer;
* :mod:`.video`: MP4 clips; :mod:`.export`: the JSONL labels format;
* :mod:`.server` (routes) and :mod:`.runner` (uvicorn in a thread): the page itself.
"""

from __future__ import annotations

from pbrl_gym.human.annotators import agreement, counts_by_annotator
from pbrl_gym.human.export import export_labels, import_labels
from pbrl_gym.human.queue import CHOICES, LabelConflictError, LabelQueue, UnknownPairError
from pbrl_gym.human.runner import LabelServer
from pbrl_gym.human.teacher import WebTeacher, WebTeacherConfig

__all__ = [
    "CHOICES",
    "LabelConflictError",
    "LabelQueue",
    "LabelServer",
    "UnknownPairError",
    "WebTeacher",
    "WebTeacherConfig",
    "agreement",
    "counts_by_annotator",
    "export_labels",
    "import_labels",
]

"""Where the repository's folders are (the checkout this package runs from)."""
from __future__ import annotations

import os

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(REPO, "scenes")
RESULTS = os.path.join(REPO, "results")
DOCS = os.path.join(REPO, "docs")
RUNS = os.path.join(REPO, "runs")

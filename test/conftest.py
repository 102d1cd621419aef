import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pytest  # noqa: E402

from atom_previz.engine import neighbors  # noqa: E402


@pytest.fixture(params=["all-pairs", "grid"])
def build(request, monkeypatch):
    """Small scenes build their lists over all pairs; "grid" makes them use the cell grid of big scenes."""
    if request.param == "grid":
        monkeypatch.setattr(neighbors, "SMALL_MEMBERS", 0)
    return request.param

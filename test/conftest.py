import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pytest  # noqa: E402

# make test runs two pytest-xdist workers (gw0, gw1): each takes its own block of ROS domains
# (ros_helpers.domain_id), 60 apart, which no two tests' domain offsets share
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw") and _worker[2:].isdigit() and "ATOM_PREVIZ_TEST_DOMAIN" not in os.environ:
    os.environ["ATOM_PREVIZ_TEST_DOMAIN"] = str(20 + (60 * int(_worker[2:])) % 200)

from atom_previz.engine.jit import prepare_cache  # noqa: E402

prepare_cache()  # as every entry point does, before any kernel runs

from atom_previz.engine import neighbors  # noqa: E402


@pytest.fixture(params=["all-pairs", "grid"])
def build(request, monkeypatch):
    """Small scenes build their lists over all pairs; "grid" makes them use the cell grid of big scenes."""
    if request.param == "grid":
        monkeypatch.setattr(neighbors, "SMALL_MEMBERS", 0)
    return request.param

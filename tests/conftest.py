"""Shared test fixtures: where the real data lives, and a skip marker for when it does not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed sequence of examples (Hypothesis' own advice for CI):
# a rare example that a change did not cause must not fail a submission. Locally the examples
# stay random, so new counter-examples keep turning up where someone is working.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


def real_data(subdir: str) -> Path:
    """Path to ../shared/data/<subdir>, or skip the test with a reason if it is absent."""
    p = SHARED_DATA / subdir
    if not p.exists():
        pytest.skip(f"real data set {p} is not present (it is not redistributable)")
    return p


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.exists():
        pytest.skip(f"{SHARED_DATA} is not present (real data is not redistributable)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def surdis_detections() -> list[dict]:
    """surdis-21: the ground-parallax detector on every frame, once per test session
    (``benchmarks.eval_surdis_tracking.detect_sequence``: drops, the annotated boxes, the in-box
    drop and the ground plane per frame). Assumed calibration: the ``surdis-assumed`` rig."""
    from assistant.settings import load_settings
    from benchmarks.eval_surdis_tracking import detect_sequence

    return detect_sequence(real_data("surdis-21"), load_settings("surdis-assumed", user=None))


@pytest.fixture(scope="session")
def surdis_walk(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """surdis-21 imported once per test session: (the source folder, the imported walk).
    Tests read the walk; none may write to it."""
    from assistant.sensing.importers.surdis import import_surdis

    src = real_data("surdis-21")
    out = tmp_path_factory.mktemp("surdis") / "walk"
    res = import_surdis(src, out)
    assert res.n_frames == 50
    return src, out

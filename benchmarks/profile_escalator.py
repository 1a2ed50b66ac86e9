"""Where the escalator tracker's time goes: ``EscalatorTracker.update`` under cProfile.

The frames are ``bench_escalator.py``'s (four windows of ``eval_escalator.py --cache DIR``:
escalator-up 4 walking, escalator-up 1 standing, escalator-down 2 walking, approach-up 1
walking; 30 frames each, twice), the candidates those of the pipeline (``find_candidates`` +
the shipped SVM). The profile is printed sorted by cumulative time. Profiling roughly doubles
the run time: use it for shares, ``bench_escalator.py`` for milliseconds.

Usage::

    .venv/bin/python benchmarks/profile_escalator.py --cache /tmp/escalator/cache4 \
        [--override settings.toml] [--top 45]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_escalator import cached_windows  # noqa: E402

from assistant.detect.classifier import DEFAULT_MODEL_PATH, StairClassifier  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, required=True,
                    help="windows rendered by eval_escalator.py --cache DIR")
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override TOML ([thresholds.escalator] ...), repeatable")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--top", type=int, default=45, help="rows of the profile to print")
    ap.add_argument("--sort", default="cumulative", choices=("cumulative", "tottime"),
                    help="order of the rows")
    args = ap.parse_args()
    st = load_settings(overrides=args.override)
    cam, th = st.rig.camera, st.thresholds
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)
    try:
        seqs = cached_windows(args.cache, args.frames, cam, th.candidates, clf)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(args.repeats):
        for items in seqs:
            tracker = EscalatorTracker(th.escalator, cam, st.rig.fps)
            for gray, cands, ts, gyro, roll, depth, grav in items:
                tracker.update(gray, cands, ts, gyro, roll_rad=roll, depth_m=depth,
                               gravity_cam=grav)
    prof.disable()
    pstats.Stats(prof).sort_stats(args.sort).print_stats(args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

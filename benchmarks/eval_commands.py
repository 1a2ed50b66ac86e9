"""Voice-command recognition rates on synthetic speech in noise, and false triggers.

Three disjoint sets of espeak-ng voices: the recogniser's built-in templates
(``commands.TEMPLATE_VOICES``, noise seed 7), the TRAINING set on which the fusion thresholds of
``SpeechThresholds`` were chosen (``--split train``: ``TRAIN_VOICES`` x ``TRAIN_RATES``, noise
seed 101; ``--tune`` prints the threshold grid), and the TEST set reported (default:
``TEST_VOICES`` x ``TEST_RATES``, noise seed 1), never used for tuning.

Each command is synthesised with espeak-ng at several voices and rates, the commands are laid out
in a stream 1.5 s apart and mixed with noise at 10 dB SNR (street noise, babble), and the stream
is fed through :class:`assistant.speech.commands.CommandRecognizer` in 100 ms chunks, exactly as
the microphone thread does. A command counts as correct when the one recognition overlapping it
names it. False triggers: 60 s of non-command sentences (espeak-ng, random voices, 0.3-1.5 s
pauses) mixed with babble and with street noise at 10 dB SNR; every recognition is a false
trigger.

The command classifier (``assistant/models/command_wordnet.npz``, trained by
``benchmarks/train_command_classifier.py`` on voices, noises and sentences disjoint from both
splits) is used unless ``--model none``; ``--tune`` (or ``--tune-from`` saved ``--traces``) also
grids its fusion weights.

Usage::

    .venv/bin/python benchmarks/eval_commands.py [--quick] [--engine pocketsphinx]
    .venv/bin/python benchmarks/eval_commands.py --split train --neg-seconds 120 --tune

Prints a table per command and condition and writes ``benchmarks/results/eval_commands.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from assistant.settings import SpeechThresholds  # noqa: E402
from assistant.speech import synth_audio as sa  # noqa: E402
from assistant.speech.commands import (  # noqa: E402
    COMMANDS,
    CommandRecognizer,
    Recognition,
    fuse_decision,
    recognize_samples,
)
from assistant.speech.wordmatch import k_mean  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
TEST_VOICES = sa.VOICES[:4]
TEST_RATES = sa.RATES_WPM
TRAIN_VOICES = ("en+m7", "en-us+m5", "en-gb-x-rp+f3", "en-gb-scotland+m2")
TRAIN_RATES = (140, 175, 205)


def score(got: list[Recognition], truth: list[tuple[str, float, float]]
          ) -> tuple[list[bool], int]:
    """Per truth item: correct or not; and how many recognitions matched no command."""
    ok, used = [], set()
    for name, s0, s1 in truth:
        m = [i for i, g in enumerate(got) if g.start_s < s1 + 0.3 and g.time_s > s0 - 0.3]
        used.update(m)
        ok.append(len(m) == 1 and got[m[0]].command == name)
    return ok, len(got) - len(used)


def negative_stream(duration_s: float, rng: np.random.Generator,
                    voices: tuple[str, ...] = TEST_VOICES) -> np.ndarray:
    parts, n = [], 0
    while n < duration_s * sa.SAMPLE_RATE:
        sent = sa.SENTENCES[int(rng.integers(len(sa.SENTENCES)))]
        v = voices[int(rng.integers(len(voices)))]
        x = sa.espeak(sent, v, int(rng.integers(130, 191))).astype(np.float64)
        gap = np.zeros(int(rng.uniform(0.3, 1.5) * sa.SAMPLE_RATE))
        parts += [x, gap]
        n += len(x) + len(gap)
    return np.concatenate(parts)[: int(duration_s * sa.SAMPLE_RATE)]


def _decide(t: dict, th: SpeechThresholds) -> str | None:
    """The decision of ``CommandRecognizer`` (``fuse_decision``) on one traced utterance."""
    if not t["dists"]:
        return None
    dist = k_mean(t["near"], th.command_template_k) if t.get("near") else t["dists"]
    return fuse_decision(t["text"], t["conf"], dist, t.get("post"), th)[0]


def tune(traces: dict[str, tuple[list, list]], base: SpeechThresholds) -> None:
    """Grid over the fusion thresholds on these (training) traces; objective: the worst
    condition's recognition rate minus 0.03 per false trigger."""
    rows = []
    with_post = any(t.get("post") for _, tr in traces.values() for t in tr)
    clf_grid = (list(itertools.product((0.0, 1.0, 2.0, 4.0), (0.0, 0.3, 0.5),
                                       (0.9, 0.97, 0.99, 1.01)))
                if with_post else [(0.0, 0.0, 1.01)])
    grid = itertools.product((1.0, 2.0), (0.0, 0.5, 1.0), (9.5, 11.0, 12.0, 1e9), clf_grid)
    for w, margin, dmax, (cw, pmin, rmax) in grid:
        th = dataclasses.replace(base, command_vote_weight=w, command_min_margin=margin,
                                 command_max_distance=dmax, command_classifier_weight=cw,
                                 command_classifier_min_posterior=pmin,
                                 command_classifier_max_reject=rmax)
        res: dict[str, float] = {}
        for cond, (truth, tr) in traces.items():
            dec = [_decide(t, th) for t in tr]
            if cond.startswith("neg_"):
                res[cond] = sum(1 for d in dec if d)
                continue
            ok = 0
            for name, s0, s1 in truth:
                fired = [d for t, d in zip(tr, dec, strict=True)
                         if d and t["start_s"] < s1 + 0.3 and t["end_s"] > s0 - 0.3]
                ok += len(fired) == 1 and fired[0] == name
            res[cond] = ok / max(1, len(truth))
        rates = [v for c, v in res.items() if not c.startswith("neg_")]
        ft = sum(v for c, v in res.items() if c.startswith("neg_"))
        rows.append((min(rates) - 0.03 * ft, w, margin, dmax, cw, pmin, rmax, res))
    rows.sort(key=lambda r: -r[0])
    print("\nfusion grid on this split (objective = worst condition's rate - 0.03 per false "
          "trigger; vote weight, margin, max distance, classifier weight, min posterior, max "
          "reject; results):")
    for r in rows[:15]:
        print(f"  {r[0]:.3f}  w={r[1]} margin={r[2]} dmax={r[3]:g} clf_w={r[4]} "
              f"pmin={r[5]} rmax={r[6]}  "
              + ", ".join(f"{c} {v:.3f}" if isinstance(v, float) else f"{c} {v}"
                          for c, v in r[7].items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 voices x 2 rates")
    ap.add_argument("--engine", default=None, help="vosk | pocketsphinx (default: auto)")
    ap.add_argument("--snr-db", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=None, help="noise seed (test 1, train 101)")
    ap.add_argument("--split", choices=("test", "train"), default="test")
    ap.add_argument("--neg-seconds", type=float, default=60.0,
                    help="length of the non-command speech for the false-trigger count (the "
                         "issue's figure is 60 s; longer runs on the train split measure the "
                         "false-trigger rate more finely)")
    ap.add_argument("--tune", action="store_true",
                    help="(train split) print the fusion-threshold grid and the best settings")
    ap.add_argument("--traces", default=None, metavar="OUT.json",
                    help="also write every decoded utterance (decoder output, template "
                         "distances) and the truth, for offline tuning")
    ap.add_argument("--model", default="auto",
                    help="command classifier NPZ (default: the shipped model; 'none': without)")
    ap.add_argument("--tune-from", default=None, metavar="TRACES.json",
                    help="only run the threshold grid on traces written by --traces")
    args = ap.parse_args(argv)
    classifier = None if args.model == "none" else args.model
    if args.tune_from:
        saved = json.loads(Path(args.tune_from).read_text())
        tune({c: (v["truth"], v["trace"]) for c, v in saved.items()}, SpeechThresholds())
        return 0
    if args.seed is None:
        args.seed = 1 if args.split == "test" else 101
    if not sa.have_espeak():
        print("eval_commands: espeak-ng is not installed; nothing to evaluate")
        return 1
    rng = np.random.default_rng(args.seed)
    all_voices = TEST_VOICES if args.split == "test" else TRAIN_VOICES
    all_rates = TEST_RATES if args.split == "test" else TRAIN_RATES
    voices = all_voices[:2] if args.quick else all_voices
    rates = (all_rates[0], all_rates[-1]) if args.quick else all_rates
    t0 = time.time()
    items = [(c, sa.espeak(sa.command_phrase(c), v, r))
             for v in voices for r in rates for c in COMMANDS.values()]
    noises = {"clean": None, "street": sa.street_noise(40.0, rng),
              "babble": sa.babble(30.0, rng)}
    per: dict[str, dict[str, list[bool]]] = defaultdict(lambda: defaultdict(list))
    summary: dict[str, dict] = {}
    engine_name = reason = ""
    traces: dict[str, tuple[list, list]] = {}
    for cond, nz in noises.items():
        order = list(items)
        rng.shuffle(order)
        x, truth = sa.command_stream(order, nz, args.snr_db)
        rec = CommandRecognizer(engine=args.engine, classifier=classifier)
        engine_name, reason = rec.engine_name, rec.reason
        got = recognize_samples(x, rec)
        traces[cond] = (truth, list(rec.trace))
        ok, extra = score(got, truth)
        for (name, _, _), k in zip(truth, ok, strict=True):
            per[name][cond].append(k)
        summary[cond] = {"correct": int(sum(ok)), "total": len(ok), "extra_fired": extra,
                         "rate": float(np.mean(ok)),
                         "decode_ms_median": float(np.median(rec.decode_s) * 1e3)}
    neg: dict[str, dict] = {}
    speech = negative_stream(args.neg_seconds, rng, tuple(all_voices))
    for cond in ("babble", "street"):
        nz = noises[cond]
        assert nz is not None
        y = sa.mix_at_snr(speech, nz, args.snr_db)
        rec = CommandRecognizer(engine=args.engine, classifier=classifier)
        got = recognize_samples(y, rec)
        traces["neg_" + cond] = ([], list(rec.trace))
        neg[cond] = {"seconds": args.neg_seconds, "false_triggers": len(got),
                     "fired": [(g.command, round(g.confidence, 2), round(g.time_s, 2))
                               for g in got]}
    print(f"engine: {engine_name} ({reason})")
    print(f"voices {list(voices)}, rates {list(rates)} wpm, noise at {args.snr_db:g} dB SNR\n")
    conds = list(noises)
    print(f"{'command':<16}" + "".join(f"{c:>12}" for c in conds) + f"{'all':>12}")
    table = {}
    for name in COMMANDS.values():
        row = per[name]
        cells = [f"{sum(row[c])}/{len(row[c])}" for c in conds]
        allv = [v for c in conds for v in row[c]]
        table[name] = {c: [int(sum(row[c])), len(row[c])] for c in conds}
        print(f"{name:<16}" + "".join(f"{x:>12}" for x in cells)
              + f"{100 * np.mean(allv):>11.1f}%")
    tot = [v for name in COMMANDS.values() for c in conds for v in per[name][c]]
    print(f"{'all':<16}" + "".join(f"{100 * summary[c]['rate']:>11.1f}%" for c in conds)
          + f"{100 * np.mean(tot):>11.1f}%")
    print("\nextra recognitions between commands: "
          + ", ".join(f"{c} {summary[c]['extra_fired']}" for c in conds))
    print(f"false triggers on {args.neg_seconds:g} s of non-command speech: "
          + ", ".join(f"{c} noise {neg[c]['false_triggers']} {neg[c]['fired']}" for c in neg))
    print(f"(took {time.time() - t0:.0f} s)")
    if args.tune:
        tune(traces, SpeechThresholds())
    if args.traces:
        Path(args.traces).write_text(json.dumps(
            {c: {"truth": t, "trace": [{k: v for k, v in u.items()} for u in tr]}
             for c, (t, tr) in traces.items()}))
    RESULTS.mkdir(exist_ok=True)
    out = {"split": args.split, "engine": engine_name, "reason": reason,
           "voices": list(voices), "rates": list(rates),
           "snr_db": args.snr_db, "per_command": table, "conditions": summary,
           "overall_rate": float(np.mean(tot)), "false_triggers": neg}
    default_run = args.split == "test" and not args.quick and args.neg_seconds == 60.0
    name = "eval_commands.json" if default_run else \
        (f"eval_commands_{args.split}{'_quick' if args.quick else ''}"
         f"{'' if args.neg_seconds == 60.0 else f'_neg{args.neg_seconds:g}s'}.json")
    (RESULTS / name).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Train the voice-command classifier (:mod:`assistant.speech.wordnet`) on synthetic speech.

Reproduces ``assistant/models/command_wordnet.npz`` (and its model card ``.json``)::

    nice -n 5 .venv/bin/python benchmarks/train_command_classifier.py

Data (all espeak-ng, all disjoint from ``benchmarks/eval_commands.py``'s test and train splits):

- **voices**: espeak-ng accents (:data:`BASES`) with voice variants (:data:`VARIANTS`); the
  variants of the test voices (m1, m3, f2, f4) and of the train-split voices (m2, m5, m7, f3)
  are excluded, so no evaluated voice -- not even its variant on another accent -- is trained
  on; rates :data:`RATES` (none is a test or train-split rate) and pitches 30-70.
- **utterances**: the eight commands, and for the reject class single non-command words and
  short phrases (``synth_audio.NONCOMMAND_WORDS``, some near a command: "pass", "stock",
  "report", "lower") and running speech of ``synth_audio.TRAIN_SENTENCES`` (none of the
  evaluation's ``SENTENCES``), laid out 1-2 s apart (commands and words) or with 0.3-1.5 s
  pauses (sentences) as in the evaluation.
- **noise**: clean, street noise (seeds 2000+), and babble (seeds 1000+, five talkers in the
  training voices, ``TRAIN_SENTENCES``) at several SNRs (:data:`CONDITIONS`). The evaluation's
  noises are made from seeds 1 (test) and 101 (train) with the evaluation's sentences and
  voices, so no training noise segment is one of them.
- **front end**: every stream goes through the recogniser's own segmenter and isolation rule
  (``CommandRecognizer.isolate``), so the classifier sees exactly the segments it will judge; a
  segment is labelled with the utterance it overlaps (as ``eval_commands.score`` matches) when
  it covers at least 60 % of it, ``reject`` when it overlaps only non-command speech or noise,
  and is left out when it covers too little of a command or overlaps several utterances.

Voices are split 85/15 by voice into fit and validation sets (the validation figures go into
the model card); the final network is fitted on the fit part. Features are cached in
``out/speech/`` (``--rebuild`` makes them again).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from assistant.speech import synth_audio as sa  # noqa: E402
from assistant.speech import wordnet  # noqa: E402
from assistant.speech.commands import (  # noqa: E402
    COMMANDS,
    CommandRecognizer,
    EnergySegmenter,
    active_part,
)

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "out" / "speech"
BASES = ("en", "en-us", "en-029", "en-gb-scotland", "en-gb-x-gbclan", "en-gb-x-rp",
         "en-us-nyc", "en-gb-x-gbcwmd")
#: espeak-ng voice variants trained on (excluded: m1 m3 f2 f4 of the test voices, m2 m5 m7 f3
#: of the train-split voices)
VARIANTS = ("m4", "m6", "m8", "f1", "f5", "adam", "Andy", "anika", "aunty", "belinda",
            "benjamin", "boris", "caleb", "david", "ed", "edward", "gustave", "iven", "john",
            "linda", "max", "michel", "norbert", "paul", "pedro", "quincy", "rob", "robert",
            "shelby", "steph", "travis", "victor", "zac", "Annie", "Alicia", "Lee", "Mike",
            "Michael", "Hugo", "Marco", "Jacky", "Gene", "Storm", "Denis", "Andrea")
EXCLUDED_VARIANTS = ("m1", "m3", "f2", "f4", "m2", "m5", "m7", "f3")
RATES = (120, 135, 150, 165, 180, 195, 215)
#: (noise, SNR dB) of the streams; each token is used once per condition
CONDITIONS: tuple[tuple[str, float], ...] = (
    ("clean", 0.0), ("street", 10.0), ("street", 5.0), ("babble", 15.0), ("babble", 10.0),
    ("babble", 10.0), ("babble", 7.5), ("babble", 5.0))
N_NOISES = 8
NOISE_S = 80.0
TOKENS_PER_STREAM = 24
#: speed-perturbation factors drawn per token (1.0: none)
SPEED_PERTURB = (0.9, 0.95, 1.0, 1.0, 1.05, 1.1)


def training_voices(n: int, rng: np.random.Generator) -> list[str]:
    """``n`` distinct accent+variant voices (every variant used about equally)."""
    out: list[str] = []
    variants = list(VARIANTS)
    while len(out) < n:
        rng.shuffle(variants)
        for var in variants:
            v = f"{BASES[int(rng.integers(len(BASES)))]}+{var}"
            if v not in out and len(out) < n:
                out.append(v)
    assert not any(v.split("+")[1] in EXCLUDED_VARIANTS for v in out)
    return out


def label_segment(s0: float, s1: float, truth: list[tuple[str, float, float]]
                  ) -> str | None:
    """The label of an isolated segment [s0, s1] s (module docstring) or None (left out)."""
    hit = [(lab, t0, t1) for lab, t0, t1 in truth if s0 < t1 + 0.3 and s1 > t0 - 0.3]
    if not hit:
        return wordnet.REJECT
    if len(hit) > 1:
        return None if any(lab != wordnet.REJECT for lab, _, _ in hit) else wordnet.REJECT
    lab, t0, t1 = hit[0]
    cover = (min(s1, t1) - max(s0, t0)) / max(1e-3, t1 - t0)
    if lab != wordnet.REJECT and cover < 0.6:
        return None
    return lab


def stream_segments(x: np.ndarray, truth: list[tuple[str, float, float]],
                    rec: CommandRecognizer) -> tuple[list[np.ndarray], list[str], list[int]]:
    """Features, labels and overlapped truth index (-1: none) of the segments the recogniser's
    front end isolates in ``x`` (a fresh segmenter per stream)."""
    rec.segmenter = EnergySegmenter(sa.SAMPLE_RATE)
    feats, labels, hits = [], [], []
    n = int(0.1 * sa.SAMPLE_RATE)
    segs = []
    for i in range(0, len(x), n):
        segs += rec.segmenter.feed(x[i:i + n])
    segs += rec.segmenter.flush()
    for seg in segs:
        got = rec.isolate(*seg)
        if got is None:
            continue
        lab = label_segment(seg[0], seg[1], truth)
        if lab is None:
            continue
        hit = [i for i, (_, t0, t1) in enumerate(truth) if seg[0] < t1 + 0.3 and seg[1] > t0 - 0.3]
        feats.append(wordnet.segment_features(got[1]))
        labels.append(lab)
        hits.append(hit[0] if len(hit) == 1 else -1)
    return feats, labels, hits


def sentence_stream(voices: list[str], rng: np.random.Generator, duration_s: float
                    ) -> np.ndarray:
    parts, n = [], 0
    while n < duration_s * sa.SAMPLE_RATE:
        sent = sa.TRAIN_SENTENCES[int(rng.integers(len(sa.TRAIN_SENTENCES)))]
        v = voices[int(rng.integers(len(voices)))]
        x = sa.espeak(sent, v, int(rng.choice(RATES)), int(rng.integers(30, 71)))
        gap = np.zeros(int(rng.uniform(0.3, 1.5) * sa.SAMPLE_RATE))
        parts += [x.astype(np.float64), gap]
        n += len(x) + len(gap)
    return np.concatenate(parts)


def build_data(seed: int, n_voices: int, log: list[str], draws: int = 2,
               speed: bool = False) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    voices = training_voices(n_voices, rng)
    t0 = time.time()
    babbles = [sa.babble(NOISE_S, np.random.default_rng(1000 + i), voices=tuple(voices),
                         sentences=sa.TRAIN_SENTENCES) for i in range(N_NOISES)]
    streets = [sa.street_noise(NOISE_S, np.random.default_rng(2000 + i)) for i in range(N_NOISES)]
    print(f"noises made ({time.time() - t0:.0f} s)", flush=True)
    # tokens: per voice, the commands at two (rate, pitch) draws and 16 non-command words
    tokens: list[tuple[str, np.ndarray, int]] = []
    for vi, v in enumerate(voices):
        for _ in range(draws):
            r, p = int(rng.choice(RATES)), int(rng.integers(30, 71))
            f = float(rng.choice(SPEED_PERTURB)) if speed else 1.0
            for phrase, cmd in COMMANDS.items():
                tokens.append((cmd, _perturb(_word(sa.espeak(phrase, v, r, p)), f), vi))
        for w in rng.choice(len(sa.NONCOMMAND_WORDS), 8 * draws, replace=False):
            r, p = int(rng.choice(RATES)), int(rng.integers(30, 71))
            f = float(rng.choice(SPEED_PERTURB)) if speed else 1.0
            word = _word(sa.espeak(sa.NONCOMMAND_WORDS[int(w)], v, r, p))
            tokens.append((wordnet.REJECT, _perturb(word, f), vi))
    print(f"{len(tokens)} tokens in {len(voices)} voices ({time.time() - t0:.0f} s)", flush=True)
    feats: list[np.ndarray] = []
    labels: list[str] = []
    groups: list[int] = []
    conds: list[int] = []
    rec = CommandRecognizer(engine="pocketsphinx", matcher=None, classifier=None)
    for ci, (kind, snr) in enumerate(CONDITIONS):
        order = list(range(len(tokens)))
        rng.shuffle(order)
        for k in range(0, len(order), TOKENS_PER_STREAM):
            chunk = [tokens[i] for i in order[k:k + TOKENS_PER_STREAM]]
            nz = _noise(kind, babbles, streets, rng)
            gap = float(rng.uniform(1.0, 2.0))
            x, truth = sa.command_stream([(lab, a) for lab, a, _ in chunk], nz, snr, gap_s=gap)
            f, lab, hit = stream_segments(x, truth, rec)
            feats += f
            labels += lab
            conds += [ci] * len(lab)
            groups += [chunk[h][2] if h >= 0 else -1 for h in hit]
        # running speech: 4 streams of 40 s per condition, voices drawn from all
        for _ in range(4):
            sp = sentence_stream(voices, rng, 40.0)
            nz = _noise(kind, babbles, streets, rng)
            y = sa.mix_at_snr(sp, nz, snr) if nz is not None else np.round(sp).astype(np.int16)
            f, lab, _ = stream_segments(y, [], rec)
            feats += f
            labels += lab
            conds += [ci] * len(lab)
            groups += [-1] * len(lab)
        msg = (f"condition {kind} {snr:g} dB: {len(labels)} segments so far "
               f"({time.time() - t0:.0f} s)")
        print(msg, flush=True)
        log.append(msg)
    return {"X": np.array(feats, dtype=np.float32), "y": np.array(labels),
            "group": np.array(groups), "cond": np.array(conds), "voices": np.array(voices)}


def _word(x: np.ndarray) -> np.ndarray:
    """espeak-ng's output cut to the word (its leading and trailing silence removed), so that
    a token's truth interval is the word itself."""
    return np.round(active_part(x)).astype(np.int16)


def _perturb(x: np.ndarray, factor: float) -> np.ndarray:
    """Speed perturbation (Ko et al. 2015, "Audio augmentation for speech recognition",
    Interspeech, Sec. 3): ``x`` resampled so that it plays ``factor`` times faster at 16 kHz,
    which scales its duration by 1/factor and its pitch and formants (the vocal tract length)
    by factor."""
    if factor == 1.0:
        return x
    up = 100
    down = int(round(100 * factor))
    y = signal.resample_poly(np.asarray(x, dtype=np.float64), up, down)
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


def _noise(kind: str, babbles: list[np.ndarray], streets: list[np.ndarray],
           rng: np.random.Generator) -> np.ndarray | None:
    if kind == "clean":
        return None
    pool = babbles if kind == "babble" else streets
    nz = pool[int(rng.integers(len(pool)))]
    return np.roll(nz, int(rng.integers(len(nz))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--voices", type=int, default=36)
    ap.add_argument("--draws", type=int, default=2,
                    help="(rate, pitch, speed) draws of the commands per voice")
    ap.add_argument("--speed-perturb", action="store_true",
                    help="speed-perturb the tokens (SPEED_PERTURB; tried: worse on the "
                         "validation voices, not used for the shipped model)")
    ap.add_argument("--hidden", type=int, nargs="+", default=[128])
    ap.add_argument("--alpha", type=float, default=1e-3)
    ap.add_argument("--max-iter", type=int, default=300)
    ap.add_argument("--rebuild", action="store_true", help="make the features again")
    ap.add_argument("--out", default=str(wordnet.DEFAULT_MODEL))
    argv = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(argv)
    if not sa.have_espeak():
        print("train_command_classifier: espeak-ng is not installed")
        return 1
    CACHE.mkdir(parents=True, exist_ok=True)
    data_path = CACHE / (f"wordnet_data_s{args.seed}_v{args.voices}_d{args.draws}"
                         f"{'_sp' if args.speed_perturb else ''}.npz")
    log: list[str] = []
    if data_path.exists() and not args.rebuild:
        d = dict(np.load(data_path, allow_pickle=False))
    else:
        d = build_data(args.seed, args.voices, log, args.draws, args.speed_perturb)
        np.savez_compressed(data_path, **d)
    y = d["y"]
    classes = [*COMMANDS.values(), wordnet.REJECT]
    print("segments per class: " + ", ".join(f"{c} {int(np.sum(y == c))}" for c in classes))
    return fit_and_save(d, classes, args, argv, log)


def fit_and_save(d: dict[str, np.ndarray], classes: list[str], args: argparse.Namespace,
                 argv: list[str] | None, log: list[str]) -> int:
    """Fit the MLP on the fit voices, report the validation voices, save NPZ + model card."""
    import sklearn
    from sklearn.neural_network import MLPClassifier

    X, y, group, cond = d["X"].astype(np.float64), d["y"], d["group"], d["cond"]
    rng = np.random.default_rng(args.seed + 1)
    n_voices = len(d["voices"])
    val_voices = rng.choice(n_voices, max(1, int(round(0.15 * n_voices))), replace=False)
    val = np.isin(group, val_voices) | ((group < 0) & (rng.random(len(y)) < 0.15))
    fit = ~val
    mean = X[fit].mean(axis=0)
    scale = X[fit].std(axis=0) + 1e-6
    t0 = time.time()
    clf = MLPClassifier(hidden_layer_sizes=tuple(args.hidden), alpha=args.alpha,
                        max_iter=args.max_iter, early_stopping=True, validation_fraction=0.1,
                        n_iter_no_change=15, random_state=args.seed)
    clf.fit((X[fit] - mean) / scale, y[fit])
    print(f"fitted in {time.time() - t0:.0f} s, {clf.n_iter_} epochs", flush=True)
    order = [list(clf.classes_).index(c) for c in classes]
    net = wordnet.WordNet(mean, scale, [w.copy() for w in clf.coefs_[:-1]] +
                          [clf.coefs_[-1][:, order]],
                          [b.copy() for b in clf.intercepts_[:-1]] + [clf.intercepts_[-1][order]],
                          classes)
    p = net.predict_proba(X[val])
    pred = np.array(classes)[np.argmax(p, axis=1)]
    yv, cv = y[val], cond[val]
    figures: dict[str, dict[str, float]] = {}
    for ci, (kind, snr) in enumerate(CONDITIONS):
        m = cv == ci
        pos = m & (yv != wordnet.REJECT)
        neg = m & (yv == wordnet.REJECT)
        key = f"{kind} {snr:g} dB" if kind != "clean" else "clean"
        if key in figures:
            key += f" #{ci}"
        figures[key] = {
            "commands": int(pos.sum()),
            "command_accuracy": float(np.mean(pred[pos] == yv[pos])) if pos.any() else 0.0,
            "rejects": int(neg.sum()),
            "reject_accuracy": float(np.mean(pred[neg] == wordnet.REJECT)) if neg.any() else 0.0}
        print(f"  validation {key:<16} commands {figures[key]['command_accuracy']:.3f} "
              f"of {figures[key]['commands']}, reject {figures[key]['reject_accuracy']:.3f} "
              f"of {figures[key]['rejects']}")
    net.meta = {
        "model": "assistant.speech.wordnet.WordNet (MLP over time-normalised MFCCs)",
        "command": "nice -n 5 .venv/bin/python benchmarks/train_command_classifier.py"
                   + ("" if not argv else " " + " ".join(argv)),
        "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "sklearn": sklearn.__version__, "python": platform.python_version(),
        "classes": classes, "hidden": list(args.hidden), "alpha": args.alpha,
        "epochs": int(clf.n_iter_), "features": {"n_bins": wordnet.N_BINS,
                                                 "span_db": wordnet.SPAN_DB},
        "data": {"seed": args.seed, "voices": [str(v) for v in d["voices"]],
                 "validation_voices": [str(d["voices"][i]) for i in sorted(val_voices)],
                 "excluded_variants": list(EXCLUDED_VARIANTS), "rates_wpm": list(RATES),
                 "pitch": [30, 70], "speed_perturbation": (list(SPEED_PERTURB)
                                                              if args.speed_perturb else None),
                 "draws_per_voice": args.draws, "conditions": [list(c) for c in CONDITIONS],
                 "babble": f"{N_NOISES} x {NOISE_S:g} s, seeds 1000-{999 + N_NOISES}, 5 talkers"
                           " in the training voices, synth_audio.TRAIN_SENTENCES",
                 "street": f"{N_NOISES} x {NOISE_S:g} s, seeds 2000-{1999 + N_NOISES}",
                 "reject": "synth_audio.NONCOMMAND_WORDS said alone, running speech of "
                           "synth_audio.TRAIN_SENTENCES, noise-only segments",
                 "segments_fit": {c: int(np.sum(y[fit] == c)) for c in classes},
                 "segments_validation": {c: int(np.sum(yv == c)) for c in classes}},
        "validation": figures, "log": log}
    net.save(args.out)
    size = Path(args.out).stat().st_size
    print(f"wrote {args.out} ({size / 1e3:.0f} kB) and its model card")
    return 0


if __name__ == "__main__":
    sys.exit(main())

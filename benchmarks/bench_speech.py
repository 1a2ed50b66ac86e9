"""Speech latencies: staircase-valid frame -> start of its announcement; command word -> effect.

1. **Announcement latency, replayed walk** -- a simulated walk (default ``approach-down`` and
   ``escalator-up``, seed 1) frame by frame through :meth:`assistant.pipeline.Pipeline.process`
   (the app's pipeline: detection, tracking, speech policy), each frame's announcements handed to
   the real :class:`assistant.speech.tts.TtsSpeaker` (pyttsx3 + espeak-ng, pre-warmed) writing
   WAV files. A staircase becomes *valid* on the first frame the policy could say it (confidence
   at least ``min_confidence``, finite distance). Latency: from handing that frame to the
   pipeline to the moment its announcement's audio is ready to play (the WAV file is written:
   pyttsx3's espeak driver hands over the audio only when the whole message is synthesised, so
   this is also when its first sample exists). Breakdown per announcement: pipeline wall time of
   that frame (and the main thread's CPU time; the edge branch runs in a worker thread), valid
   frame -> handed to the speaker, queue wait in the speaker, synthesis. Announcements the
   policy deferred to a later frame (rate limit) are listed apart with their walk-time delay: on
   a replay slower than real time their wall-clock delay means nothing.
2. **Announcement latency, speech stage alone** -- 30 scripted staircases appearing (policy ->
   queue -> engine thread -> WAV written), so that the speech part is measured on many samples
   even when the walk yields few staircases.
3. **Voice command to effect** -- commands (espeak-ng, 2 voices, street noise at 10 dB SNR) fed
   in 100 ms chunks through :meth:`assistant.speech.commands.CommandListener.process` (what the
   microphone thread runs). Latency = audio time from the end of the word to the end of the
   chunk in which the command fired (segmentation hang-over) + the wall time of that
   ``process`` call (recognition), i.e. when ``on_command`` ran -- the app pauses/resumes in it.
   The CPU time (``time.thread_time``) of that call is reported beside it.
4. **Recogniser CPU per second of audio** -- the summed CPU time (``time.thread_time``) of all
   ``process`` calls divided by the audio length, for the street stream of 3. and for two
   busier ones: commands in babble, and 60 s of non-command speech in babble (every isolated
   word-like piece is decoded, template-matched and classified); below 1 s/s it keeps up in
   real time on one core. The slowest single 100 ms chunk is reported too (the microphone
   queue holds 10 s of audio, so a slow chunk delays but loses nothing).

Usage::

    .venv/bin/python benchmarks/bench_speech.py [--scenarios approach-down escalator-up]
                                                [--skip-walk]

Prints a table and writes ``benchmarks/results/speech.json`` (``speech_commands.json`` with
``--skip-walk``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.settings import SpeechThresholds, UserSettings, load_settings  # noqa: E402
from assistant.speech import synth_audio as sa  # noqa: E402
from assistant.speech.commands import COMMANDS, SAMPLE_RATE, CommandListener  # noqa: E402
from assistant.speech.policy import SpeechPolicy, WorldState, timeline  # noqa: E402
from assistant.speech.sinks import FileSink  # noqa: E402
from assistant.speech.tts import TtsSpeaker  # noqa: E402
from assistant.types import Staircase  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"


def _stats(x: list[float]) -> dict[str, float]:
    if not x:
        return {"n": 0}
    a = np.asarray(x)
    return {"n": len(x), "median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "max_ms": float(a.max())}


STAIR_TOPICS = ("stairs", "escalator", "kerb", "landing")


def walk_latency(scenarios: list[str], seed: int) -> dict:
    """Valid frame -> audio ready, with its breakdown (see the module docstring)."""
    from assistant.pipeline import Pipeline
    from assistant.sensing.simulate import make_walk

    settings = load_settings("oakd-helmet", "default")
    th = settings.thresholds.speech
    out: dict = {"per_scenario": {}, "first_announcement_ms": [], "synth_start_ms": [],
                 "breakdown": []}
    for sc in scenarios:
        walk = make_walk(sc, seed, settings.rig)
        pipe = Pipeline(settings)
        with tempfile.TemporaryDirectory(prefix="bench-speech-") as tmp:
            sp = TtsSpeaker(settings.user, th, wav_dir=tmp, play=False)
            said = FileSink(Path(tmp) / "said.jsonl", rate_wpm=settings.user.speech_rate_wpm)
            t0_walk: int | None = None
            valid_seen: set[int] = set()
            # staircase id -> (frame index, t_frame, pipeline wall ms, pipeline CPU ms, ts_ns)
            pending: dict[int, tuple[int, int, float, float, int]] = {}
            firsts: list[tuple[str, int, int, float, float, int, int]] = []
            n = 0
            for fb, _truth in walk.frames():
                t_frame = time.perf_counter_ns()
                c0 = time.thread_time()
                res = pipe.process(fb)
                proc_ms = (time.perf_counter_ns() - t_frame) / 1e6
                cpu_ms = (time.thread_time() - c0) * 1e3
                t0_walk = fb.timestamp_ns if t0_walk is None else t0_walk
                for s in res.staircases:  # valid = what the policy would announce
                    if (s.id not in valid_seen and s.confidence >= th.min_confidence
                            and np.isfinite(s.first_step_distance_m)):
                        valid_seen.add(s.id)
                        pending[s.id] = (n, t_frame, proc_ms, cpu_ms, fb.timestamp_ns)
                for sid in [k for k, v in pending.items() if fb.timestamp_ns - v[4] > 2e9]:
                    del pending[sid]  # not said within 2 s of walk time: a re-identified flight
                for a in res.announcements:
                    sp.say(a)
                    said.say(a)
                    if a.topic in STAIR_TOPICS and pending:
                        sid = min(pending, key=lambda k: pending[k][0])
                        f_idx, t_valid, p_ms, c_ms, ts_valid = pending.pop(sid)
                        if f_idx == n:  # said on the frame that made it valid
                            firsts.append((a.text, t_valid, time.perf_counter_ns(), p_ms, c_ms,
                                           0, f_idx))
                        else:  # the policy deferred it (rate limit) or another id was said
                            out.setdefault("deferred", []).append({
                                "scenario": sc, "text": a.text, "valid_frame": f_idx,
                                "frames_later": n - f_idx,
                                "walk_delay_s": round((fb.timestamp_ns - ts_valid) / 1e9, 2)})
                n += 1
            sp.wait_idle(30.0)
            sp.close()
            pipe.close()
            said.close()
            out.setdefault("timelines", {})[sc] = timeline(said.records, t0_walk)
            lat, syn, texts = [], [], []
            for text, t_valid, t_handed, p_ms, c_ms, frames_later, f_idx in firsts:
                rec = next((r for r in sp.spoken if r.text == text and r.handed_ns >= t_valid),
                           None)
                if rec is None:
                    continue  # replaced by a newer message before it was said
                lat.append((rec.audio_ready_ns - t_valid) / 1e6)
                syn.append((rec.synth_start_ns - t_valid) / 1e6)
                texts.append(text)
                out["breakdown"].append({
                    "scenario": sc, "text": text, "valid_frame": f_idx,
                    "announced_frames_later": frames_later,
                    "pipeline_valid_frame_ms": round(p_ms, 1),
                    "pipeline_valid_frame_cpu_ms": round(c_ms, 1),
                    "valid_to_handed_ms": round((t_handed - t_valid) / 1e6, 1),
                    "queue_wait_ms": round((rec.synth_start_ns - t_handed) / 1e6, 1),
                    "synthesis_ms": round((rec.audio_ready_ns - rec.synth_start_ns) / 1e6, 1),
                    "total_ms": round((rec.audio_ready_ns - t_valid) / 1e6, 1)})
            out.setdefault("warmup_ms", []).append(round(sp.warmup_ms, 1))
        out["per_scenario"][sc] = {"frames": n, "staircase_announcements": texts,
                                   "latency_ms": [round(v, 1) for v in lat]}
        out["first_announcement_ms"] += lat
        out["synth_start_ms"] += syn
    out["summary"] = _stats(out["first_announcement_ms"])
    out["synth_start_summary"] = _stats(out["synth_start_ms"])
    bd = out["breakdown"]
    out["breakdown_median_ms"] = {k: float(np.median([r[k] for r in bd])) for k in (
        "pipeline_valid_frame_ms", "pipeline_valid_frame_cpu_ms", "valid_to_handed_ms",
        "queue_wait_ms", "synthesis_ms", "total_ms")} if bd else {}
    return out


def speech_stage_latency(n: int = 30) -> dict:
    user, th = UserSettings(), SpeechThresholds()
    pol = SpeechPolicy(user, th)
    lat, syn = [], []
    with tempfile.TemporaryDirectory(prefix="bench-speech-") as tmp:
        sp = TtsSpeaker(user, th, wav_dir=tmp, play=False)
        for i in range(n):
            s = Staircase(i, tuple([None] * (6 + i % 10)), "down" if i % 2 else "up",  # type: ignore[arg-type]
                          "fixed", 2.0 + (i % 4) * 0.7, (i % 5 - 2) * 12.0, 0.0, 8, 0.9)
            t0 = time.perf_counter_ns()
            for a in pol.decide(WorldState(int(i * 10e9), (s,))):
                sp.say(a)
            sp.wait_idle(10.0)
            rec = sp.spoken[-1]
            lat.append((rec.audio_ready_ns - t0) / 1e6)
            syn.append((rec.synth_start_ns - t0) / 1e6)
        sp.close()
    return {"summary": _stats(lat), "synth_start_summary": _stats(syn)}


def command_latency(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    items = [(c, sa.espeak(sa.command_phrase(c), v, 160))
             for v in sa.VOICES[:2] for c in COMMANDS.values()]
    x, truth = sa.command_stream(items, sa.street_noise(30.0, rng), 10.0)
    fired: list[tuple[str, float]] = []
    lst = CommandListener(UserSettings(), lambda name, conf: fired.append((name, 0.0)))
    chunk = int(0.1 * SAMPLE_RATE)
    lat, cpu, correct = [], [], 0
    cpu_total = 0.0
    for i in range(0, len(x), chunk):
        t0, c0 = time.perf_counter(), time.thread_time()
        got = lst.process(x[i:i + chunk])
        wall, cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        cpu_total += cpu_s
        t_audio_end = (i + len(x[i:i + chunk])) / SAMPLE_RATE
        for r in got:
            m = [t for t in truth if t[1] - 0.3 < r.time_s < t[2] + 0.5]
            if m and m[0][0] == r.command:
                correct += 1
                lat.append((t_audio_end - m[0][2] + wall) * 1e3)
                cpu.append(cpu_s * 1e3)
    return {"commands": len(truth), "recognised": correct, "engine": lst.engine_name,
            "summary": _stats(lat), "cpu_of_firing_call": _stats(cpu),
            "cpu_s_per_audio_s": cpu_total / (len(x) / SAMPLE_RATE)}


def recogniser_cpu(seed: int, seconds: float = 60.0) -> dict:
    """CPU time (``time.thread_time``) of ``CommandListener.process`` per second of audio, and
    the slowest single call, on streams that keep the recogniser busy: commands in babble at
    10 dB and non-command speech in babble at 10 dB (every isolated word-like piece is decoded,
    matched and classified)."""
    rng = np.random.default_rng(seed + 500)
    items = [(c, sa.espeak(sa.command_phrase(c), v, 160))
             for v in sa.VOICES[:2] for c in COMMANDS.values()]
    bab = sa.babble(40.0, rng)
    cmd_x, _ = sa.command_stream(items, bab, 10.0)
    parts, n = [], 0
    while n < seconds * SAMPLE_RATE:
        y = sa.espeak(sa.SENTENCES[int(rng.integers(len(sa.SENTENCES)))], sa.VOICES[0], 160)
        parts += [y.astype(np.float64), np.zeros(int(rng.uniform(0.3, 1.5) * SAMPLE_RATE))]
        n += len(parts[-1]) + len(parts[-2])
    neg_x = sa.mix_at_snr(np.concatenate(parts)[: int(seconds * SAMPLE_RATE)], bab, 10.0)
    out = {}
    chunk = int(0.1 * SAMPLE_RATE)
    for name, x in (("commands_in_babble", cmd_x), ("speech_in_babble", neg_x)):
        lst = CommandListener(UserSettings(), lambda name, conf: None)
        calls = []
        for i in range(0, len(x), chunk):
            c0 = time.thread_time()
            lst.process(x[i:i + chunk])
            calls.append(time.thread_time() - c0)
        dur = len(x) / SAMPLE_RATE
        out[name] = {"audio_s": round(dur, 1), "cpu_s": round(sum(calls), 2),
                     "cpu_s_per_audio_s": round(sum(calls) / dur, 3),
                     "slowest_call_ms": round(1e3 * max(calls), 1),
                     "utterances_decoded": len(lst.recognizer.decode_s)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["approach-down", "escalator-up"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skip-walk", action="store_true")
    args = ap.parse_args(argv)
    res: dict = {}
    if not args.skip_walk:
        res["walk"] = walk_latency(args.scenarios, args.seed)
    res["speech_stage"] = speech_stage_latency()
    res["command_to_effect"] = command_latency(args.seed)
    res["recogniser_cpu"] = recogniser_cpu(args.seed)

    def row(name: str, s: dict, target: str) -> None:
        if not s.get("n"):
            print(f"{name:<52} {'(no samples)':>10}")
            return
        print(f"{name:<52} {s['n']:>4} {s['median_ms']:>9.0f} {s['p90_ms']:>9.0f} "
              f"{s['max_ms']:>9.0f}   {target}")

    print(f"{'latency':<52} {'n':>4} {'median':>9} {'p90':>9} {'max':>9}   target (ms)")
    if "walk" in res:
        w = res["walk"]
        row("walk: valid frame -> audio ready (WAV written)", w["summary"], "<= 300 median")
        row("walk: valid frame -> synthesis starts", w["synth_start_summary"], "")
        print(f"    breakdown (medians, ms): {w['breakdown_median_ms']}")
        for r in w["breakdown"]:
            print(f"    {r}")
        for r in w.get("deferred", []):
            print(f"    deferred (walk time, not counted above): {r}")
        for sc, d in w["per_scenario"].items():
            print(f"    {sc}: {d['frames']} frames, first announcements "
                  f"{list(zip(d['staircase_announcements'], d['latency_ms'], strict=True))}")
    row("speech stage: decide -> audio ready", res["speech_stage"]["summary"], "")
    row("speech stage: decide -> synthesis starts",
        res["speech_stage"]["synth_start_summary"], "")
    c = res["command_to_effect"]
    row(f"command end of word -> on_command ({c['engine']}, {c['recognised']}/"
        f"{c['commands']} recognised)", c["summary"], "<= 1000")
    row("    CPU time of that process() call (thread_time)", c["cpu_of_firing_call"], "")
    print(f"recogniser CPU per second of audio: street commands "
          f"{c['cpu_s_per_audio_s']:.3f} s/s; "
          + "; ".join(f"{k} {v['cpu_s_per_audio_s']:.3f} s/s (slowest 100 ms chunk "
                      f"{v['slowest_call_ms']:.0f} ms, {v['utterances_decoded']} utterances "
                      f"in {v['audio_s']:g} s)" for k, v in res["recogniser_cpu"].items()))
    for sc, text in res.get("walk", {}).get("timelines", {}).items():
        print(f"\nannouncement timeline of {sc} (walk time, priority, topic, text):\n{text}")
    RESULTS.mkdir(exist_ok=True)
    # a run without the walk does not overwrite the full results
    name = "speech_commands.json" if args.skip_walk else "speech.json"
    (RESULTS / name).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

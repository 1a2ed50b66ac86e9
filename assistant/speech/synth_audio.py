"""Synthetic test audio for the voice-command recogniser: espeak-ng speech, babble, street noise.

Used by ``tests/speech`` and ``benchmarks/eval_commands.py`` (no recordings can be shipped):

- :func:`espeak` -- a phrase spoken by espeak-ng (``espeak-ng --stdout -v VOICE -s RATE``),
  resampled from 22.05 kHz to 16 kHz with a polyphase filter (``scipy.signal.resample_poly``).
- :func:`babble` -- several talkers of random non-command sentences overlapped, the standard
  construction of babble noise (as in NOISEX-92's "babble": many voices in a canteen).
- :func:`street_noise` -- traffic-like noise: brown (1/f^2) noise low-passed at 1 kHz, plus a
  band of tyre/engine rumble, with slow amplitude swells of passing cars.
- :func:`mix_at_snr` -- noise scaled so that the speech-to-noise power ratio is the given SNR,
  speech power measured over its active part (frames within 30 dB of the loudest), as in
  ITU-T P.56's active speech level.
"""

from __future__ import annotations

import shutil
import subprocess
import wave
from io import BytesIO

import numpy as np
from scipy import signal

SAMPLE_RATE = 16000

VOICES = ("en-us+m3", "en+f2", "en-gb+m1", "en-us+f4", "en+m7")
RATES_WPM = (130, 160, 190)

#: sentences with none of the command words (babble and the false-trigger test)
SENTENCES = (
    "The weather today is rather cloudy with a chance of rain in the afternoon.",
    "My sister bought a new bicycle last week and rides it to work.",
    "Could you hand me the blue cup on the kitchen table.",
    "We walked to the station and waited for the train to arrive.",
    "I think it will be sunny tomorrow morning.",
    "The library closes at eight on weekdays and at six on Saturday.",
    "He ordered a coffee with milk and a slice of apple cake.",
    "There is a new bakery around the corner from the post office.",
    "Our neighbours have a small dog that barks at the postman.",
    "The meeting was moved to Thursday because of the holiday.",
    "She found her keys in the pocket of her winter coat.",
    "The bus was crowded so we decided to walk home instead.",
    "Tomatoes grow well in the garden when the summer is warm.",
    "Please remember to buy bread and cheese on the way back.",
    "The children played football in the park until it got dark.",
    "A light wind came from the sea and the air smelled of salt.",
    "I have read that book twice and I still like the ending.",
    "The shop on the left sells fresh fruit and vegetables.",
    "Yesterday the train was late by almost twenty minutes.",
    "They painted the kitchen yellow and the bedroom green.",
    "Hello there, nice to see you again.",
    "Yes, that sounds fine to me.",
    "No thanks, I already had lunch.",
    "Okay, see you later.",
    "What time is it now?",
    "Good morning, how are you today?",
)

#: sentences for *training* the command classifier only (babble and the reject class): none
#: holds a command word, none is in :data:`SENTENCES` (the evaluation's)
TRAIN_SENTENCES = (
    "The river runs past the old mill and under the stone bridge.",
    "I usually take the early train when I visit my parents.",
    "Put the plates in the cupboard next to the glasses.",
    "Our team won the match after a long and tiring game.",
    "The museum has a large collection of old maps and clocks.",
    "Would you like some tea or would you prefer juice.",
    "The road was closed for repairs all through the summer.",
    "My brother works at a hospital on the other side of town.",
    "We need more paper for the printer in the office.",
    "The garden looks lovely after the rain last night.",
    "She plays the piano every evening after dinner.",
    "The hotel room had a view of the harbour and the boats.",
    "Turn left at the church and then go straight on.",
    "I forgot my umbrella at the cinema on Friday.",
    "The baby slept through the whole journey.",
    "There are twelve eggs in the box on the shelf.",
    "He fixed the broken chair with glue and a few nails.",
    "The market opens early on Sunday mornings.",
    "Can you tell me where the nearest pharmacy is.",
    "The cat is sleeping on the warm window ledge.",
    "We had fish and chips by the seaside.",
    "The doctor said I should drink more water.",
    "This jacket is too small for me now.",
    "The concert was cancelled because the singer was ill.",
    "They are building a new school near the park.",
    "I lost my gloves somewhere between here and the bank.",
    "Thank you very much for your help.",
    "Sure, I can do that this afternoon.",
    "Maybe we could meet on Tuesday instead.",
    "Excuse me, is this seat taken.",
    "Right, let me think about it.",
    "The phone rang twice and then it went quiet.",
)

#: single words and short phrases said on their own, for the classifier's reject class (some
#: sound like a command: "pass", "stock", "report", "lower"); none is a command
NONCOMMAND_WORDS = (
    "yes", "no", "okay", "hello", "thanks", "sorry", "please", "wait", "left", "right",
    "straight", "go", "come", "here", "there", "where", "what", "why", "now", "later",
    "pass", "pose", "paws", "cause", "ease", "rose", "resort", "reason", "result", "assume",
    "stock", "stuck", "top", "step", "stairs", "stay", "start", "station", "statue", "state",
    "report", "repair", "repeal", "reply", "retreat", "quiet", "quite", "queer",
    "quicker", "water", "lower", "louse", "ladder", "powder", "chowder", "many",
    "money", "honey", "how much", "how are you", "steps", "stepping", "hey", "hi", "bye",
    "morning", "evening", "coffee", "bus", "train", "door", "window", "table", "phone",
    "listen", "look", "careful", "watch out", "excuse me", "one", "two", "three", "four",
    "five", "seven", "ten", "twenty", "fine", "good", "great", "nice", "maybe", "never",
    "always", "shop", "street", "corner", "music", "pizza", "banana", "tomorrow", "sister",
    "doctor", "picture", "famous", "pillow", "yellow", "lemon",
)


def have_espeak() -> bool:
    return shutil.which("espeak-ng") is not None


def espeak(text: str, voice: str = "en-us", rate_wpm: int = 160, pitch: int | None = None
           ) -> np.ndarray:
    """``text`` spoken by espeak-ng as int16 samples at 16 kHz (``pitch``: espeak-ng's ``-p``,
    0-99, default the voice's own).

    Raises FileNotFoundError when espeak-ng is not installed, RuntimeError when it fails.
    """
    exe = shutil.which("espeak-ng")
    if exe is None:
        raise FileNotFoundError("espeak-ng is not installed (apt-get install espeak-ng)")
    cmd = [exe, "--stdout", "-v", voice, "-s", str(int(rate_wpm))]
    if pitch is not None:
        cmd += ["-p", str(int(pitch))]
    res = subprocess.run([*cmd, text], capture_output=True, timeout=60)
    if res.returncode != 0:
        raise RuntimeError(f"espeak-ng failed for voice {voice}: {res.stderr.decode()[-200:]}")
    with wave.open(BytesIO(_fix_stream_header(res.stdout)), "rb") as w:
        sr = w.getframerate()
        x = np.frombuffer(w.readframes(w.getnframes()), dtype=np.int16).astype(np.float64)
    g = np.gcd(int(sr), SAMPLE_RATE)
    y = signal.resample_poly(x, SAMPLE_RATE // g, int(sr) // g)
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


def _fix_stream_header(data: bytes) -> bytes:
    """espeak-ng --stdout writes 0xFFFFFFFF as the data size; patch in the real sizes."""
    b = bytearray(data)
    if len(b) >= 44 and b[:4] == b"RIFF":
        b[4:8] = (len(b) - 8).to_bytes(4, "little")
        idx = b.find(b"data", 12)
        if idx >= 0:
            b[idx + 4: idx + 8] = (len(b) - idx - 8).to_bytes(4, "little")
    return bytes(b)


def active_power(x: np.ndarray, frame: int = 160, range_db: float = 30.0) -> float:
    """Mean power of the frames within ``range_db`` of the loudest frame."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x) // frame
    if n == 0:
        return float(np.mean(x ** 2)) if len(x) else 0.0
    p = np.mean(x[: n * frame].reshape(n, frame) ** 2, axis=1)
    top = p.max()
    if top <= 0:
        return 0.0
    return float(np.mean(p[p >= top * 10 ** (-range_db / 10)]))


def mix_at_snr(speech: np.ndarray, noise: np.ndarray, snr_db: float) -> np.ndarray:
    """``speech + a * noise`` (noise tiled/cut to length) at ``snr_db``, int16, no clipping
    beyond int16 range (the mix is scaled down if it would clip)."""
    s = np.asarray(speech, dtype=np.float64)
    nz = np.resize(np.asarray(noise, dtype=np.float64), len(s))
    ps, pn = active_power(s), float(np.mean(nz ** 2))
    a = np.sqrt(ps / (pn * 10 ** (snr_db / 10))) if pn > 0 and ps > 0 else 0.0
    y = s + a * nz
    peak = np.max(np.abs(y)) if len(y) else 0.0
    if peak > 32000:
        y *= 32000 / peak
    return np.round(y).astype(np.int16)


def babble(duration_s: float, rng: np.random.Generator, n_talkers: int = 5,
           voices: tuple[str, ...] = VOICES, sentences: tuple[str, ...] = SENTENCES
           ) -> np.ndarray:
    """Overlapped espeak-ng speech of random sentences by ``n_talkers`` talkers (float64).

    Each talker is a track of random ``sentences`` (default :data:`SENTENCES`, the
    evaluation's; none holds a command word) in voices
    drawn from ``voices``, at 140-200 wpm, each sentence scaled to unit active power and followed
    by 0-0.1 s of silence; the tracks start at random offsets within the first second and are
    summed. The evaluation's babble uses the default :data:`VOICES` (the test voices and one
    more, the hardest case: the babble sounds like the speaker); the recogniser's templates use
    their own voices (:func:`assistant.speech.commands.espeak_templates`).
    """
    n = int(duration_s * SAMPLE_RATE)
    out = np.zeros(n)
    for k in range(n_talkers):
        track = np.zeros(0)
        while len(track) < n:
            sent = sentences[int(rng.integers(len(sentences)))]
            v = voices[(k + int(rng.integers(len(voices)))) % len(voices)]
            x = espeak(sent, v, int(rng.integers(140, 200))).astype(np.float64)
            x /= np.sqrt(active_power(x)) + 1e-9
            track = np.concatenate([track, x, np.zeros(int(rng.integers(0, 1600)))])
        off = int(rng.integers(0, SAMPLE_RATE))
        out += np.roll(track[:n], off)
    return out


def street_noise(duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """Traffic-like noise (float64): low-passed brown noise, engine rumble, car swells."""
    n = int(duration_s * SAMPLE_RATE)
    brown = signal.lfilter([1.0], [1.0, -0.999], rng.standard_normal(n))  # leaky 1/f^2
    b, a = signal.butter(4, 1000 / (SAMPLE_RATE / 2), "low")
    lowp = signal.lfilter(b, a, brown - np.mean(brown))
    b2, a2 = signal.butter(2, [60 / (SAMPLE_RATE / 2), 300 / (SAMPLE_RATE / 2)], "band")
    rumble = signal.lfilter(b2, a2, rng.standard_normal(n))
    lowp /= np.std(lowp) + 1e-9
    rumble /= np.std(rumble) + 1e-9
    t = np.arange(n) / SAMPLE_RATE
    swell = 1.0 + 0.6 * np.sin(2 * np.pi * t / float(rng.uniform(4, 9)) + rng.uniform(0, 6))
    hiss = rng.standard_normal(n) * 0.15
    return (lowp + 0.7 * rumble) * swell + hiss


def command_phrase(command: str) -> str:
    """The spoken phrase of a command name (``how_many_steps`` -> ``how many steps``)."""
    return command.replace("_", " ")


def command_stream(items: list[tuple[str, np.ndarray]], noise: np.ndarray | None, snr_db: float,
                   gap_s: float = 1.5) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    """Commands separated by ``gap_s`` of silence, each mixed with ``noise`` at ``snr_db``
    (noise runs continuously through the gaps at the same level).

    Returns the int16 stream and the truth ``(command, start_s, end_s)`` of each command.
    """
    gap = np.zeros(int(gap_s * SAMPLE_RATE))
    parts, truth, t = [gap], [], gap_s
    for name, x in items:
        parts.append(x.astype(np.float64))
        truth.append((name, t, t + len(x) / SAMPLE_RATE))
        t += len(x) / SAMPLE_RATE + gap_s
        parts.append(gap)
    clean = np.concatenate(parts)
    if noise is None:
        return np.round(clean).astype(np.int16), truth
    # one gain for the whole stream: set from the mean active power of the commands
    ps = float(np.mean([active_power(x) for _, x in items])) if items else 1.0
    nz = np.resize(np.asarray(noise, dtype=np.float64), len(clean))
    pn = float(np.mean(nz ** 2))
    a = np.sqrt(ps / (pn * 10 ** (snr_db / 10)))
    y = clean + a * nz
    peak = float(np.max(np.abs(y)))
    if peak > 32000:
        y *= 32000 / peak
    return np.round(y).astype(np.int16), truth


def write_wav(path: str, x: np.ndarray, sr: int = SAMPLE_RATE) -> None:
    with wave.open(path, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(np.asarray(x, dtype=np.int16).tobytes())

"""Speech enhancement before recognition: a Wiener filter with decision-directed a-priori SNR.

The gain of each short-time spectral bin is the Wiener gain ``G = xi / (1 + xi)`` of the a-priori
SNR ``xi``, estimated by the decision-directed rule of Ephraim & Malah (1984), "Speech
enhancement using a minimum mean-square error short-time spectral amplitude estimator", IEEE
TASSP 32(6), Sec. IV (Eq. 51)::

    xi_k(t) = a * G_k(t-1)^2 * gamma_k(t-1) + (1 - a) * max(gamma_k(t) - 1, 0)

with the a-posteriori SNR ``gamma = |Y|^2 / N`` -- the combination with the Wiener gain is that of
Scalart & Vieira Filho (1996), "Speech enhancement based on a priori signal to noise
estimation", ICASSP, Sec. 2. ``N`` is the noise power spectrum, estimated from audio known to
hold no command (the segmenter's lead-in before an utterance). The gain is floored at
``g_min`` (-20 dB by default) to limit musical noise; the signal is rebuilt by overlap-add of the
filtered 32 ms Hann frames (50 % overlap) with the noisy phase.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

SAMPLE_RATE = 16000
NPERSEG = 512
NOVERLAP = 256


def noise_spectrum(noise: np.ndarray) -> np.ndarray:
    """Mean power spectrum (NPERSEG // 2 + 1,) of ``noise`` samples (int16 or float), in the
    STFT scaling of :func:`wiener_enhance`. At least one frame's worth is needed."""
    x = np.asarray(noise, dtype=np.float64).ravel()
    if len(x) < NPERSEG:
        x = np.pad(x, (0, NPERSEG - len(x)), mode="reflect" if len(x) > 1 else "constant")
    _, _, z = signal.stft(x, SAMPLE_RATE, nperseg=NPERSEG, noverlap=NOVERLAP, boundary=None,
                          padded=False)
    return np.mean(np.abs(z) ** 2, axis=1)


def wiener_enhance(pcm: np.ndarray, noise_power: np.ndarray, a: float = 0.98,
                   g_min: float = 0.1) -> np.ndarray:
    """``pcm`` (int16 or float samples at 16 kHz) with the noise of spectrum ``noise_power``
    attenuated (module docstring). Returns int16 samples of the same length."""
    x = np.asarray(pcm, dtype=np.float64).ravel()
    n = len(x)
    if n == 0:
        return np.zeros(0, dtype=np.int16)
    _, _, y = signal.stft(x, SAMPLE_RATE, nperseg=NPERSEG, noverlap=NOVERLAP)
    npow = np.maximum(np.asarray(noise_power, dtype=np.float64), 1e-10)[:, None]
    gamma = (np.abs(y) ** 2) / npow
    gains = np.empty_like(gamma)
    g_prev = np.ones(gamma.shape[0])
    gam_prev = np.ones(gamma.shape[0])
    for t in range(gamma.shape[1]):
        xi = a * g_prev ** 2 * gam_prev + (1.0 - a) * np.maximum(gamma[:, t] - 1.0, 0.0)
        g = np.maximum(xi / (1.0 + xi), g_min)
        gains[:, t] = g
        g_prev, gam_prev = g, gamma[:, t]
    _, out = signal.istft(y * gains, SAMPLE_RATE, nperseg=NPERSEG, noverlap=NOVERLAP)
    out = out[:n]
    if len(out) < n:
        out = np.pad(out, (0, n - len(out)))
    return np.clip(np.round(out), -32768, 32767).astype(np.int16)

"""The Wiener pre-filter (decision-directed a-priori SNR)."""

from __future__ import annotations

import numpy as np

from assistant.speech import denoise


def test_wiener_filter_raises_the_snr_of_a_tone_in_noise() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(32000) / 16000
    tone = 3000 * np.sin(2 * np.pi * 440 * t) * (t > 0.5)
    noise = rng.normal(0, 1000, len(t))
    y = denoise.wiener_enhance(tone + noise, denoise.noise_spectrum(noise[:8000]))
    assert y.dtype == np.int16 and len(y) == len(t)
    err_in = np.mean(noise[8000:] ** 2)
    err_out = np.mean((y[8000:].astype(float) - tone[8000:]) ** 2)
    assert err_out < 0.25 * err_in  # > 6 dB better
    # noise alone is attenuated to about the gain floor
    assert np.std(y[1000:7000]) < 0.2 * np.std(noise[1000:7000])


def test_clean_speech_passes_nearly_unchanged() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(0, 3000, 16000) * np.hanning(16000)
    y = denoise.wiener_enhance(x, denoise.noise_spectrum(rng.normal(0, 3, 4000)))
    assert np.std(y.astype(float) - x) < 0.05 * np.std(x)
    assert len(denoise.wiener_enhance(np.zeros(0), np.ones(257))) == 0

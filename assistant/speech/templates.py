"""Phrasing of every announcement, one table per language.

The policy (:mod:`assistant.speech.policy`) decides *what* to say as a list of phrase keys with
arguments; this module turns them into words. Adding a language means adding one table with the
same keys to :data:`TEMPLATES` -- no logic changes. Plural forms are ``{"one": ..., "other": ...}``
(the CLDR plural categories, enough for English and German; a language needing more categories
adds them and :func:`plural` picks ``"other"`` when a category is absent).

Phrases are short and front-load the hazard ("stairs down, 2 metres, 12 steps"), following the
guidance of Giudice & Legge (2008), "Blind navigation and the role of technology", Sec. 25.3.4:
speech output for blind travellers should be brief, give the most safety-relevant fact first, and
use egocentric directions ("left", "right") rather than compass terms.
"""

from __future__ import annotations

import math

from assistant.errors import ProfileError

Plural = dict[str, str]

TEMPLATES: dict[str, dict[str, str | Plural]] = {
    "en": {
        "sep": ", ",
        "up": "up",
        "down": "down",
        "stairs": "stairs {direction}",
        "escalator": "escalator going {direction}",
        "kerb_down": "kerb down",
        "kerb_up": "step up",
        "drop": "drop",
        "danger": "careful, {what}",
        "correction": "correction: {what}",
        "metres": {"one": "{n} metre", "other": "{n} metres"},
        "half_metre": "half a metre",
        "feet": {"one": "{n} foot", "other": "{n} feet"},
        "steps": {"one": "{n} step", "other": "{n} steps"},
        "steps_left": {"one": "{n} step left", "other": "{n} steps left"},
        "steps_at_least": {"one": "at least {n} step", "other": "at least {n} steps"},
        "steps_left_at_least": {"one": "at least {n} step left",
                                "other": "at least {n} steps left"},
        "last_step": "last step",
        "slightly_left": "slightly left",
        "slightly_right": "slightly right",
        "left": "on your left",
        "right": "on your right",
        "landing": "landing",
        "landing_then": "landing, then {what}",
        "end_of_stairs": "end of stairs",
        "depth_unreliable": "depth unreliable, slow down",
        "depth_back": "depth back",
        "started": "assistant started",
        "paused": "paused",
        "resumed": "resumed",
        "stopping": "assistant stopping",
        "camera_lost": "camera lost, stop and wait",
        "camera_back": "camera back",
        "mic_missing": "microphone missing, voice commands off",
        "imu_missing": "motion sensor missing, distances less reliable",
        "speech_engine_failed": "speech engine failed",
        "no_stairs": "no stairs ahead",
        "paused_status": "paused, say resume to continue",
        "quieter": "quieter",
        "louder": "louder",
        "nothing_to_repeat": "nothing said yet",
        "on_stairs": "on stairs {direction}",
    },
    "de": {
        "sep": ", ",
        "up": "aufwärts",
        "down": "abwärts",
        "stairs": "Treppe {direction}",
        "escalator": "Rolltreppe {direction}",
        "kerb_down": "Bordstein abwärts",
        "kerb_up": "Stufe aufwärts",
        "drop": "Absturzkante",
        "danger": "Achtung, {what}",
        "correction": "Korrektur: {what}",
        "metres": {"one": "{n} Meter", "other": "{n} Meter"},
        "half_metre": "halber Meter",
        "feet": {"one": "{n} Fuß", "other": "{n} Fuß"},
        "steps": {"one": "{n} Stufe", "other": "{n} Stufen"},
        "steps_left": {"one": "noch {n} Stufe", "other": "noch {n} Stufen"},
        "steps_at_least": {"one": "mindestens {n} Stufe", "other": "mindestens {n} Stufen"},
        "steps_left_at_least": {"one": "noch mindestens {n} Stufe",
                                "other": "noch mindestens {n} Stufen"},
        "last_step": "letzte Stufe",
        "slightly_left": "leicht links",
        "slightly_right": "leicht rechts",
        "left": "links",
        "right": "rechts",
        "landing": "Absatz",
        "landing_then": "Absatz, dann {what}",
        "end_of_stairs": "Ende der Treppe",
        "depth_unreliable": "Tiefe unzuverlässig, langsam gehen",
        "depth_back": "Tiefe wieder da",
        "started": "Assistent gestartet",
        "paused": "pausiert",
        "resumed": "fortgesetzt",
        "stopping": "Assistent wird beendet",
        "camera_lost": "Kamera verloren, stehen bleiben",
        "camera_back": "Kamera wieder da",
        "mic_missing": "kein Mikrofon, Sprachbefehle aus",
        "imu_missing": "Bewegungssensor fehlt, Entfernungen ungenauer",
        "speech_engine_failed": "Sprachausgabe gestört",
        "no_stairs": "keine Treppe voraus",
        "paused_status": "pausiert, sage weiter zum Fortsetzen",
        "quieter": "leiser",
        "louder": "lauter",
        "nothing_to_repeat": "noch nichts gesagt",
        "on_stairs": "auf der Treppe {direction}",
    },
}

FEET_PER_METRE = 1.0 / 0.3048


def table(language: str) -> dict[str, str | Plural]:
    """The phrase table of ``language`` (e.g. ``"en"``); ProfileError if there is none."""
    try:
        return TEMPLATES[language]
    except KeyError:
        raise ProfileError(
            f"user profile: language {language!r} has no speech templates; "
            f"available: {sorted(TEMPLATES)} (add a table to assistant/speech/templates.py)"
        ) from None


def phrase(language: str, key: str, **kw: object) -> str:
    """One phrase of ``language`` with its ``{placeholders}`` filled from ``kw``."""
    t = table(language)[key]
    if isinstance(t, dict):
        raise KeyError(f"template {key!r} is a plural form; use plural()")
    return t.format(**kw)


def plural(language: str, key: str, n: int) -> str:
    """The plural-form phrase ``key`` for the count ``n`` (``"12 steps"``, ``"1 step"``)."""
    t = table(language)[key]
    if not isinstance(t, dict):
        return t.format(n=n)
    form = t.get("one" if n == 1 else "other", t["other"])
    return form.format(n=n)


def join(language: str, parts: list[str]) -> str:
    """Parts joined with the language's separator, empty parts dropped."""
    sep = table(language)["sep"]
    assert isinstance(sep, str)
    return sep.join(p for p in parts if p)


def distance(language: str, distance_m: float, units: str) -> str:
    """A spoken distance: whole metres (``"2 metres"``, ``"half a metre"`` below 0.75 m) or
    whole feet (at least 1). Rounds half up to the nearest unit; never says zero.

    Parameters
    ----------
    distance_m : float
        Horizontal distance in metres (finite, >= 0).
    units : {"metric", "imperial"}
    """
    if not math.isfinite(distance_m):
        raise ValueError(f"distance must be finite, got {distance_m!r}")
    if units == "imperial":
        return plural(language, "feet", max(1, int(math.floor(distance_m * FEET_PER_METRE + 0.5))))
    if distance_m < 0.75:
        return phrase(language, "half_metre")
    return plural(language, "metres", max(1, int(math.floor(distance_m + 0.5))))


def bearing(language: str, bearing_deg: float, slight_deg: float, side_deg: float) -> str:
    """``"slightly left"`` / ``"on your right"`` / ``""`` (straight ahead) for a bearing in
    degrees, positive = right."""
    a = abs(bearing_deg)
    if not math.isfinite(bearing_deg) or a < slight_deg:
        return ""
    side = "right" if bearing_deg > 0 else "left"
    if a < side_deg:
        return phrase(language, f"slightly_{side}")
    return phrase(language, side)

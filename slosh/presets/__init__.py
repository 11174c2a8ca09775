"""Named studies that ship with the service: a base scenario plus its dispersion grid."""

from __future__ import annotations

from . import apollo

PRESETS = {
    "apollo-sm-jettison": {
        "title": "Apollo 7-11 service-module jettison: retrograde motion from propellant slosh",
        "scenario": apollo.base_scenario,
        "grid": apollo.study_grid,
    },
}


def preset_names() -> list[str]:
    return list(PRESETS)


def get_preset(name: str) -> dict:
    """`{"name", "title", "scenario", "grid"}` as fresh JSON-ready data; KeyError if unknown."""
    entry = PRESETS[name]
    return {"name": name, "title": entry["title"], "scenario": entry["scenario"](), "grid": entry["grid"]()}

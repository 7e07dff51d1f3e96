"""The detector's text vocabulary: the paper's part classes, in a fixed order for YOLO class ids.

Labels stay text everywhere in RAPID (DESIGN.md); class ids exist only inside a model file and the
YOLO label files of a training set, and are mapped back to these strings at the model boundary.
"""

from __future__ import annotations

__all__ = ["PART_LABELS", "FASTENER_LABELS", "normalise_label"]

PART_LABELS: tuple[str, ...] = (
    "bolt",
    "busbar",
    "interior screw",
    "nut",
    "orange cover",
    "screw",
    "screw hole",
)
"""The seven classes of the research detector, in the shipped model's class-id order."""

FASTENER_LABELS: frozenset[str] = frozenset({"bolt", "interior screw", "nut", "screw"})


def normalise_label(text: str) -> str:
    """Lower-case, single-spaced, underscores as spaces: `"Screw_Hole"` -> `"screw hole"`."""
    return " ".join(str(text).replace("_", " ").lower().split())

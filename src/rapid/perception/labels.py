"""The detector's text vocabulary: the paper's part classes, in a fixed order for YOLO class ids.

Labels stay text everywhere in RAPID (DESIGN.md); class ids exist only inside a model file and the
YOLO label files of a training set, and are mapped back to these strings at the model boundary.
"""

from __future__ import annotations

__all__ = [
    "PART_LABELS",
    "FASTENER_LABELS",
    "PLAN_LABEL_CLASSES",
    "normalise_label",
    "detector_class",
]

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


PLAN_LABEL_CLASSES: dict[str, str] = {
    "large screw": "bolt",
    "module screw": "interior screw",
    "small busbar": "busbar",
    "large busbar": "busbar",
    "controller busbar": "busbar",
    "hole": "screw hole",
}
"""Plan labels that name a detector class by another word."""

_KIND_CLASSES = {"nut": "nut", "bolt": "bolt", "busbar": "busbar", "connector": "orange cover"}


def detector_class(label: str, kind: str | None = None) -> str | None:
    """The detector class a plan part is seen as (`"large screw"` -> `"bolt"`), None if none."""
    lab = normalise_label(label)
    if lab in PART_LABELS:
        return lab
    if lab in PLAN_LABEL_CLASSES:
        return PLAN_LABEL_CLASSES[lab]
    return _KIND_CLASSES.get(str(kind or "").lower())

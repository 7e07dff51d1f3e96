"""The cell's motion modes, in a module light enough for the commands' argument parsers.

`"planned"` (the default): every motion planned and checked in the collision model, transfers in
gantry-only and arm-only phases; `"direct"`: unchecked synchronised joint moves (the twin only).
`rapid.skills.cell` says what each does.
"""

__all__ = ["DEFAULT_MOTION", "MOTION_MODES"]

MOTION_MODES = ("direct", "planned")
DEFAULT_MOTION = "planned"
"""The cell's motion mode unless told otherwise (every command's `--motion` default)."""

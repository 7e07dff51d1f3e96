"""rapid.motion."""

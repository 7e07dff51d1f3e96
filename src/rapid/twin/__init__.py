"""rapid.twin."""

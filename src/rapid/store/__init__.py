"""rapid.store."""

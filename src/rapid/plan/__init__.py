"""rapid.plan."""

"""rapid.devices."""

"""rapid.sequencing."""

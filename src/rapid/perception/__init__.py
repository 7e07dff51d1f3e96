"""Perception: detectors, 2D-to-3D lifting, the object memory, registration, evaluation."""

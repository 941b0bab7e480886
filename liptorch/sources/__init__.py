"""Data sources: the virtual range scanner, the ICT Face Model and the synthetic speaker."""

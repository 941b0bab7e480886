"""liptorch: speaker-specific 3D lip models from laser range scans."""
__version__ = "0.1.0"

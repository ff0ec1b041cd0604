"""Position2Go FMCW radar: frame simulator, range-Doppler altitude pipeline, device adapter."""

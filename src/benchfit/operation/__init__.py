"""What a damper does in operation: the excitation inferred from online records (the cold cavity, the mode fit,
the tip-force spectral density); the Monte Carlo of each candidate under it builds on simulate/forced.py."""

"""What a damper does in operation: the excitation inferred from online records (the cold cavity, the mode fit,
the tip-force spectral density); the Monte Carlo of each candidate under it builds on simulate/forced.py."""

#: bumped whenever the what-if's results change for the same inputs and settings, so that a run made before is not
#: reused for them (2: the mode checks, the closure always at scale 1, the per-cavity decision; 3: excursions per
#: hour per margin; 4: the decision on the excursion rate's interval); here, not in
#: whatif.py, so that the runner reads it without importing the Monte Carlo (half a second at every start)
RESULTS_REVISION = 4

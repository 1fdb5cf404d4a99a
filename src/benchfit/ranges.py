"""Physical ranges shared by the campaign schema and the command line (no imports: the CLI starts fast)."""

#: damper assembly weights that can mean something: a gram to ten kilograms
WEIGHT_RANGE_G = (1.0, 1.0e4)

#: seeds of the Monte Carlo and of synthetic campaigns (numpy's SeedSequence takes any non-negative integer; 32 bits
#: are plenty and easy to state)
SEED_RANGE = (0, 2**32 - 1)

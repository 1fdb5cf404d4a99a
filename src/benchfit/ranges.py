"""Physical ranges shared by the campaign schema and the command line (no imports: the CLI starts fast)."""

#: damper assembly weights that can mean something: a gram to ten kilograms
WEIGHT_RANGE_G = (1.0, 1.0e4)

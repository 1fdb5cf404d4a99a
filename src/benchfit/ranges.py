"""Physical ranges shared by the campaign schema and the command line (no imports: the CLI starts fast)."""

#: damper assembly weights that can mean something: a gram to ten kilograms
WEIGHT_RANGE_G = (1.0, 1.0e4)

#: seeds of the Monte Carlo and of synthetic campaigns (numpy's SeedSequence takes any non-negative integer; 32 bits
#: are plenty and easy to state)
SEED_RANGE = (0, 2**32 - 1)

#: the elastic contact's kt / k1 the simulator accepts: beyond 1e4 the Jenkins contact is the rigid slider to 1e-4
#: in amplitude (the paper's shape, drives 0.05-1.25) while its stick-slip segments chatter (1e5 failed, 1e8 did not
#: end): a stiffer contact is the rigid one
KAPPA_CONTACT_RANGE = (0.01, 1.0e4)

"""What benchfit implements, and where it comes from (``benchfit --cite`` prints this).

Equation numbers in the code ("Eq. N") are those of the first reference.
"""

REFERENCES = """\
benchfit implements, and cites by equation number throughout:

  [1] "Damping of vibrations in superconducting quarter wave resonators", TRIUMF, the ISAC-II
      superconducting linac (106 MHz and 141 MHz quarter-wave resonators): the analytic
      maximum-response model of the friction damper (Eqs. 1-23), the bench measurement chain
      and Eq. 24, the damper weights and the RF power they imply (Secs. IV-V).

Also used:

  [2] A. Facco, "Mechanical mode damping in superconducting low beta resonators", Proceedings of
      the Eighth Workshop on RF Superconductivity (SRF'97), Abano Terme (Padova), Italy, 1997:
      the friction damper itself (INFN-LNL).
  [3] J. P. Den Hartog, "Forced vibrations with combined Coulomb and viscous friction",
      Transactions of the ASME, Applied Mechanics, 53 (1930-31) 107-115: the exact harmonically
      forced Coulomb oscillator that the simulator reproduces for an immovable damper.
"""

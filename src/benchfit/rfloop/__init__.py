"""The RF loop around a microphonic cavity: the field envelope in baseband, the LLRF controller, the amplifier.

:mod:`~benchfit.rfloop.cavity` holds the closed forms (steady field, forward power, the linear loop's transfer
functions), :mod:`~benchfit.rfloop.settings` the controller and amplifier settings with their checks,
:mod:`~benchfit.rfloop.kernel` the exact time-domain loop (the ground truth), :mod:`~benchfit.rfloop.fastpath` the
linear response plus exact windows around each saturation (what the operation what-if runs), and
:mod:`~benchfit.rfloop.need` the amplifier power a cavity needs and the loaded Q that minimises it.
"""

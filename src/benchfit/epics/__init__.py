"""Online records straight from the control system: EPICS Channel Access waveform PVs joined into records
(``benchfit acquire``), and a soft IOC that serves a campaign's records for tests and demos (``benchfit serve-ioc``).

:mod:`~benchfit.epics.buffers` joins buffers and finds the gaps (pure, no network);
:mod:`~benchfit.epics.files` writes the records benchfit reads (HDF5) and a ``survey.yaml`` fragment;
:mod:`~benchfit.epics.acquire` is the Channel Access client (caproto's threading client);
:mod:`~benchfit.epics.ioc` the soft IOC (caproto's asyncio server, loopback only);
:mod:`~benchfit.epics.network` the loopback-only Channel Access environment the tests and the demo use.
"""

"""Logs of the bus, one module per concern: :mod:`~dbc.log.reader` (streaming candump reader),
:mod:`~dbc.log.decode`, :mod:`~dbc.log.stats` (timing, bus load), :mod:`~dbc.log.e2e`,
:mod:`~dbc.log.series`, :mod:`~dbc.log.synth` (synthetic logs) and the ``canlog`` tool."""

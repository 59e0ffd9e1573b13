"""Everything CAN: the DBC, E2E-protected frames, bus opening, the socketcand broker, ISO-TP/UDS, traces.

Modules (the DBC ``rover.dbc`` is the one source of ids and layouts):

* :mod:`bus.dbc` -- loads the DBC once; ids, E2E Data IDs, generated fast codecs.
* :mod:`bus.e2e` -- AUTOSAR E2E Profile 1: sender alive counters, receiver checks and counters.
* :mod:`bus.messages` -- sensor set (4 frames), MOTOR_CMD, ECU heartbeat; :class:`~bus.messages.SensorAssembler`.
* :mod:`bus.spec` -- :func:`~bus.spec.open_bus` from a bus spec string.
* :mod:`bus.broker` -- the socketcand-protocol broker (``rover bus serve``).
* :mod:`bus.trace`, :mod:`bus.trace_stats` -- record / decode / statistics of traces.
* :mod:`bus.isotp_link` -- ISO-TP links carrying UDS (the ECU's endpoint, the tester's stack).

Transport only: ``bus`` imports ``firmware_model`` and nothing else of the project; what runs on the
bus (the ECU node, the plant node, the bench) is :mod:`hil`.
"""

"""Everything CAN: the DBC, E2E-protected frames, bus opening, the socketcand broker, ISO-TP/UDS, traces.

Modules (the DBC ``rover.dbc`` is the one source of ids and layouts):

* :mod:`bus.dbc` -- loads the DBC once; ids, E2E Data IDs, generated fast codecs.
* :mod:`bus.e2e` -- AUTOSAR E2E Profile 1: sender alive counters, receiver checks and counters.
* :mod:`bus.messages` -- sensor set (4 frames), MOTOR_CMD, ECU heartbeat; :class:`~bus.messages.SensorAssembler`.
* :mod:`bus.spec` -- :func:`~bus.spec.open_bus` from a bus spec string.
* :mod:`bus.socketcand_client` -- python-can's socketcand client, raising when the server closes.
* :mod:`bus.broker` -- the socketcand-protocol broker (``rover bus serve``): the server, loop and lifecycle.
* :mod:`bus.broker_core` -- the broker's defaults, counters, client, channel and what a mode is.
* :mod:`bus.broker_modes` -- the mode table; one command to the client's mode.
* :mod:`bus.broker_nobus` -- NO_BUS mode: the handshake up to ``< open CH >`` (upstream's ``state_nobus.c``).
* :mod:`bus.broker_raw` -- RAW mode: ``send`` / ``senderror``, every frame out (``state_raw.c``).
* :mod:`bus.broker_bcm` -- BCM mode: cyclic jobs, subscriptions, content filters (``state_bcm.c``).
* :mod:`bus.broker_control` -- CONTROL mode: ``statistics`` (``state_control.c``).
* :mod:`bus.broker_isotp` -- ISO-TP mode: a can-isotp channel per client (``state_isotp.c``).
* :mod:`bus.broker_channels` -- the channel registry; the frame path from a sender to the other clients.
* :mod:`bus.broker_budget` -- output queues under the memory budget, shedding, writes.
* :mod:`bus.broker_accept` -- listening (connection limit, accept() back-off), the beacon, malloc_trim.
* :mod:`bus.broker_limits` -- the bounds' data structures: output queue, bus emulation, accept back-off.
* :mod:`bus.broker_protocol` -- the socketcand ASCII protocol as text: parsing, formats, the beacon.
* :mod:`bus.trace`, :mod:`bus.trace_stats` -- record / decode / statistics of traces.
* :mod:`bus.isotp_link` -- ISO-TP links carrying UDS (the ECU's endpoint, the tester's stack).

Transport only: ``bus`` imports ``firmware_model`` and nothing else of the project; what runs on the
bus (the ECU node, the plant node, the bench) is :mod:`hil`.
"""

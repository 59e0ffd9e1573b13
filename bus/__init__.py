"""Everything CAN: the DBC, E2E-protected frames, bus opening, the socketcand broker, ISO-TP/UDS, traces.

Modules (the DBC ``rover.dbc`` is the one source of ids and layouts):

* ``dbc`` -- loads the DBC once; ids, E2E Data IDs, generated fast codecs
* ``e2e`` -- AUTOSAR E2E Profile 1: sender alive counters, receiver checks and counters
* ``messages`` -- sensor set (4 frames), MOTOR_CMD, ECU heartbeat; :class:`~bus.messages.SensorAssembler`
* ``spec`` -- :func:`~bus.spec.open_bus` from a bus spec string
* ``socketcand_client`` -- python-can's socketcand client, raising when the server closes
* ``broker`` -- the socketcand-protocol broker (``rover bus serve``): the server, loop and lifecycle
* ``broker_session`` -- one client's session: reading, framing, dispatch, how it ends (one client's fault is its own)
* ``broker_core`` -- the broker's defaults, counters, client, channel and what a mode is
* ``broker_modes`` -- the mode table; one command to the client's mode
* ``broker_nobus`` -- NO_BUS mode: the handshake up to ``< open CH >`` (upstream's ``state_nobus.c``)
* ``broker_raw`` -- RAW mode: ``send`` / ``senderror``, every frame out (``state_raw.c``)
* ``broker_bcm`` -- BCM mode: cyclic jobs, subscriptions, content filters (``state_bcm.c``)
* ``broker_control`` -- CONTROL mode: ``statistics`` (``state_control.c``)
* ``broker_isotp`` -- ISO-TP mode: a can-isotp channel per client (``state_isotp.c``)
* ``broker_channels`` -- the channel registry; the frame path from a sender to the other clients
* ``broker_budget`` -- output queues under the memory budget, shedding, writes
* ``broker_accept`` -- listening (connection limit, accept() back-off), the beacon, malloc_trim
* ``broker_limits`` -- the bounds' data structures: output queue, bus emulation, accept back-off
* ``broker_protocol`` -- the socketcand ASCII protocol as text: parsing, formats, the beacon
* ``trace`` -- recording every frame of a bus (python-can's Logger) and decoding a trace with the DBC
* ``trace_formats`` -- the trace formats recorded and read (every one python-can writes and reads back, .gz too)
* ``mf4_support`` -- python-can's ``.mf4`` support loaded only by a process that opens a ``.mf4`` trace
* ``trace_read`` -- reading a trace through python-can's readers: streamed, bounded, one line per problem
* ``id_filter`` -- candump-style ``ID:MASK`` filters as python-can ``can_filters``, matched on traces
* ``trace_stats`` -- statistics of a trace: rates and gaps, E2E errors, per-cycle latency, missing cycles
* ``isotp_link`` -- ISO-TP links carrying UDS (the ECU's endpoint, the tester's stack)

Transport only: ``bus`` imports ``firmware_model`` and nothing else of the project; what runs on the
bus (the ECU node, the plant node, the bench) is :mod:`hil`.
"""

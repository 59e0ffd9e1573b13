"""Everything CAN: the DBC, E2E-protected frames, bus opening, the socketcand broker, ISO-TP/UDS, traces."""

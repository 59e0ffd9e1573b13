"""The on-board controller as a small MCU would run it: integer arithmetic only.

Modules: ``spec`` (shared constants and the Q-format table), ``fixedpoint``
(C-like int helpers), ``sigmoid`` (LUT), ``perceptron`` (scalar and batch
forward pass, ground threshold), ``genome`` (quantization, image, JSON file),
``ecu`` (state machine, watchdog, genome slots), ``footprint`` (flash/RAM/ops),
``control`` (the ECU's control step: this model or the C firmware), ``uds_server`` +
``uds_security`` (the UDS server) and ``uds_dids`` (its data identifiers: the one table the
tester ``hil.tester`` decodes with). The firmware in C
lives in ``c/`` with its generated header (``c_header``), builds (``c_build``), ctypes
binding (``c_impl``), test vectors (``c_vectors``), QEMU runs (``c_emulate``), compiled
footprint (``c_footprint``) and export for an MCU project (``c_export``).
"""

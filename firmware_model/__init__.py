"""The on-board controller as a small MCU would run it: integer arithmetic only.

Modules: ``spec`` (shared constants and the Q-format table), ``fixedpoint``
(C-like int helpers), ``sigmoid`` (LUT), ``perceptron`` (scalar and batch
forward pass, ground threshold), ``genome`` (quantization, image, JSON file),
``ecu`` (state machine, watchdog, genome slots), ``footprint`` (flash/RAM/ops).
"""

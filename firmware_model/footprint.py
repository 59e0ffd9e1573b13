"""Memory and compute footprint of the firmware, derived from the implementation.

* flash bytes: the sigmoid table (entries x 2 bytes), the two genome slots
  (active + staging, ``IMAGE_SIZE`` each), and the 2-byte threshold-independent
  constants the control path uses (the Q12 one, the Q15 neutral word).
* RAM bytes: :data:`firmware_model.ecu.RAM_C_LAYOUT` (the ECU's RAM variables)
  plus the control path's working set (20 x int32 inputs, 2 x int32 accumulators,
  2 x uint16 motor words).
* operations per cycle: counted by running one real control cycle of the scalar
  firmware with an :class:`~firmware_model.opcount.OpCounter` attached.
"""

from __future__ import annotations

from firmware_model.ecu import RAM_C_LAYOUT
from firmware_model.genome import IMAGE_SIZE
from firmware_model.perceptron import OpCounter, SensorWords, controller_step
from firmware_model.sigmoid import LUT_SIZE
from firmware_model.spec import (
    ADC_MAX,
    N_GENES,
    N_GROUND,
    N_INPUTS,
    N_LATERAL,
    N_OUTPUTS,
)

_CONTROL_CONSTANTS_BYTES = 2 * 2  #: INPUT_ONE (Q12 1.0) and MOTOR_STEER_STRAIGHT as uint16 (the stop word is 0)


def flash_bytes() -> dict[str, int]:
    """Flash use by item, and the total."""
    items = {"sigmoid_lut": LUT_SIZE * 2, "genome_slots": 2 * IMAGE_SIZE, "constants": _CONTROL_CONSTANTS_BYTES}
    items["total"] = sum(items.values())
    return items


def ram_bytes() -> dict[str, int]:
    """RAM use by item (ECU variables and the control path's working set), and the total."""
    items = {name: count * size for name, (_ctype, count, size) in RAM_C_LAYOUT.items()}
    items["inputs_q12"] = N_INPUTS * 4
    items["accumulators_q26"] = N_OUTPUTS * 4
    items["motor_words_q15"] = N_OUTPUTS * 2
    items["total"] = sum(items.values())
    return items


def ops_per_cycle() -> dict[str, int]:
    """Primitive operations of one control cycle, counted by running it."""
    ops = OpCounter()
    words = SensorWords(ground=(ADC_MAX // 2,) * N_GROUND, lateral=(0,) * N_LATERAL, speed=2048, wheel=2048)
    controller_step(words, (0,) * N_GENES, ops=ops)
    return dict(sorted(ops.counts.items()))

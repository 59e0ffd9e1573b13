"""The DBC's physical units: cantools decodes the frames the plant and the ECU put on the bus into the plant's
own physical values of the same cycle (speed in m/s, angles in degrees), while the wire words and the
generated codec stay the raw integers; MOTOR_CMD is event-triggered."""

from __future__ import annotations

import numpy as np
from plant_reference import speed_command, steering_command

from bus import dbc
from bus.e2e import E2ESender
from bus.messages import encode_motor_command, encode_sensor_frames
from firmware_model import genome
from firmware_model.perceptron import SensorWords, controller_step_batch
from firmware_model.spec import ADC_MAX, STEER_MAX_DEG, VMAX_M_S
from plant.arena import load_terrain
from plant.world import BatchPlant


def test_cantools_physical_values_are_the_plants_own() -> None:
    g = genome.quantize(genome.random_genes(np.random.default_rng(5))).reshape(1, -1)
    plant = BatchPlant(load_terrain("original"), 0, np.array([0]), 40)
    sender = E2ESender()
    body, motor = dbc.message("SENS_BODY"), dbc.message("MOTOR_CMD")
    speed_lsb, wheel_lsb = 2 * VMAX_M_S / ADC_MAX, 2 * STEER_MAX_DEG / ADC_MAX
    for cycle in range(30):
        sensed = plant.sense()
        w = SensorWords(
            tuple(int(v) for v in sensed.ground[0]),
            tuple(int(v) for v in sensed.lateral[0]),
            int(sensed.speed[0]),
            int(sensed.wheel[0]),
        )
        frames = encode_sensor_frames(cycle, w, sender)
        phys = body.decode(bytes(frames[-1].data))  # scaled: m/s and degrees
        raw = body.decode(bytes(frames[-1].data), scaling=False)
        assert (raw["Speed"], raw["Wheel"]) == (w.speed, w.wheel)  # the wire words are unchanged
        # the plant's measured speed and wheel angle, within half a word's LSB (the words are rounded)
        assert abs(phys["Speed"] - plant.forward[0]) <= speed_lsb / 2 + 1e-12
        assert abs(phys["Wheel"] - plant.delta[0]) <= wheel_lsb / 2 + 1e-9
        motor_words = controller_step_batch(sensed, g)
        cmd = encode_motor_command(cycle, int(motor_words[0, 0]), int(motor_words[0, 1]), sender)
        m = motor.decode(bytes(cmd.data))
        # the plant's own reading of the same words: exactly what it actuates (the reference form of
        # plant.actuators.actuate's commands, equal to it bit for bit: test_plant_kernels.py)
        assert abs(m["Speed"] - float(speed_command(motor_words[0, 0]))) < 1e-12
        assert abs(m["Steer"] - float(steering_command(motor_words[0, 1]))) < 1e-9
        assert dbc.codec("MOTOR_CMD").unpack(bytes(cmd.data))[3:] == tuple(int(v) for v in motor_words[0])
        plant.step(motor_words)
    assert {s.unit for s in body.signals if s.name in ("Speed", "Wheel")} == {"m/s", "deg"}
    assert {s.unit for s in motor.signals if s.name in ("Speed", "Steer")} == {"m/s", "deg"}


def test_motor_cmd_is_event_triggered_with_its_timing() -> None:
    m = dbc.message("MOTOR_CMD")
    attrs = m.dbc.attributes
    assert m.send_type == "Event" and not m.cycle_time
    assert attrs["ResponseDeadline"].value == 100 and attrs["GenMsgDelayTime"].value == 0
    for name in dbc.SENSOR_FRAMES:  # the sensor set stays cyclic at the cycle period
        assert dbc.message(name).cycle_time == 100 and dbc.message(name).send_type == "Cyclic"

"""The on-board controller as a small MCU would run it: integer arithmetic only.

Modules:

* ``spec`` -- the interface constants both sides agree on, the Q-format table
* ``errors`` -- the one error family (:class:`~firmware_model.errors.RoverError`), its exit codes, the signal policy
* ``atomic_file`` -- the one atomic file write (temp O_EXCL | O_NOFOLLOW, fsync, os.replace) every package uses
* ``scratch`` -- temporary directories owned by a live process, swept by the next start once it has died
* ``fixedpoint`` -- C-like integer helpers: explicit wrap, saturation and rounding
* ``sigmoid`` -- the logistic sigmoid as a lookup table with linear interpolation (paper eq. 1)
* ``perceptron`` -- the controller: ground threshold, input scaling, the scalar and batch forward pass
* ``batch_kernel`` -- the compiled (numba) batch controller: inputs, perceptron and LUT sigmoid in one loop
* ``genome`` -- the one quantization of host floats, the binary image UDS downloads, the JSON genome file
* ``ecu`` -- the ECU core: state machine, watchdog, cycle-counter checks, genome slots, fault counters
* ``control`` -- the ECU's control step behind one interface, and this model's implementation of it
* ``footprint`` -- the firmware's memory and compute footprint (flash, RAM, operations per step)
* ``opcount`` -- operation counting for the footprint: the scalar firmware counts what it executes
* ``uds_server`` -- the ECU's UDS (ISO 14229-1) server: request bytes in, response bytes out
* ``uds_security`` -- SecurityAccess 0x27 level 1: seed -> key, the seed source, the attempt counter
* ``uds_dids`` -- the data identifiers of 0x22: the one table the ECU serves and ``hil.tester`` decodes

The package is pure: it imports no other package of the project. It is the reference the
compiled firmware (the ``firmware`` package: C sources, generators, builds, QEMU) is proven equal to.
"""

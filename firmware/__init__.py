"""The firmware as compiled: the C99 ECU for a Cortex-M4, its generators, host and target builds, QEMU.

Modules:

* ``header`` -- the generated C header ``c/rfw_spec.h``: every constant and the sigmoid LUT, from the model
* ``dbc_header`` -- the generated C header ``c/rfw_frames.h``: CAN ids, lengths, E2E Data IDs, pack/unpack from the DBC
* ``build`` -- building the C firmware: the host shared library, the Cortex-M4 objects and QEMU image
* ``host`` -- the C firmware on the host: the ctypes binding of the library ``build`` compiles
* ``host_ecu`` -- the C ECU core (``c/rfw_ecu.c``) on the host: ctypes binding, event sequences run in C
* ``uds_header`` -- the generated C header ``c/rfw_uds_spec.h``: the UDS server's tables and numbers, from the model
* ``host_uds`` -- the C UDS server and ISO-TP on the host: ctypes binding, request and frame level
* ``vectors`` -- deterministic test vectors for the C firmware and their digest (Python half of ``c/rfw_vectors.c``)
* ``qemu`` -- the C firmware on an emulated Cortex-M4 (QEMU ``mps2-an386``) running the test vectors
* ``compiled_size`` -- the whole C ECU's compiled footprint (``arm-none-eabi-size``) against its budgets
* ``figures_script`` -- the figures image's scripted inputs (a UDS download, control cycles) and their host run
* ``figures`` -- the whole ECU on QEMU: stack high-water mark, instructions per cycle and per UDS download
* ``export`` -- ``rover firmware export``: the C firmware and one genome as a drop-in for an MCU project
* ``slcan_codec`` -- the C SLCAN (LAWICEL) engine of ``c/rfw_slcan.c`` on the host (ctypes), for its tests
* ``slcan_bus`` -- python-can's ``slcan`` on the board's TCP UART with bulk reads and writes
* ``board`` -- the emulated board on the host: QEMU ``mps2-an386`` booted with the PIL image, python-can ``slcan``
* ``pil_protocol`` -- the control-step server's frames, host side (layout in ``c/mps2_an386/rfw_pil.h``)
* ``flash_image`` -- the C ECU's flash image (``rfw_flash_t``) as bytes: the one mapping to and from its fields
* ``pil`` -- processor in the loop: the control step on the emulated board, and the slcan <-> bus bridge

The C sources live in ``c/`` (the portable firmware, and the ``mps2_an386/`` board). The package imports
``firmware_model`` (the reference it is proven equal to, and what its header is generated from) and ``bus``
(the DBC its frames come from), nothing above them; ``hil`` chooses which implementation an ECU runs.
"""

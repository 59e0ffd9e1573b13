"""Everything that runs on the bus: the ECU node, the plant node, the bench, trace replay, the UDS tester.

Modules:

* ``ecu_node`` -- the firmware model behind its CAN face
* ``firmware_impl`` -- which firmware the ECU runs (``python``, ``c``): the one factory of its control step
* ``plant_node`` -- N = 1 of the same plant, closed through the ECU (:meth:`PlantNode.drive`)
* ``plant_outcome`` -- what the plant node reports: fault counters, loop figures, its options
* ``bench`` -- starts broker, firmware and plant, uploads the genome, stops it all (:func:`run_bench`)
* ``bench_outcome`` -- a bench run's outcome and its disturbances
* ``isolation`` -- which bus a bench uses, a channel of its own, a busy channel refused
* ``flash_file`` -- the ECU's flash across restarts
* ``flash_lock`` -- one ECU per flash file: the lock a firmware process holds
* ``child`` -- the entry point of the bench's child processes
* ``processes`` -- spawning and stopping them
* ``replay`` -- a fresh ECU on a recorded trace (its watchdog trips where the live ECU announced it did)
* ``trace_genome`` -- the genome a trace's UDS download carries
* ``tester`` -- the host's UDS client: genome download
* ``uds_requests`` -- the tester's everyday requests (read a DID, reset, session, scan), one answer each
"""

"""Everything that runs on the bus: the ECU node, the plant node, the bench, trace replay, the UDS tester.

Modules: ``ecu_node`` (the firmware model behind its CAN face), ``plant_node`` (N = 1 of the same plant,
closed through the ECU), ``bench`` (starts broker, firmware and plant, uploads the genome, stops it all),
``child`` (the entry point of the bench's child processes), ``processes`` (spawning and stopping them),
``replay`` (a fresh ECU on a recorded trace), ``tester`` (the host's UDS client: genome download).
"""

"""The ``rover`` command line: one entry point, one ``cmd_*`` module per command group or top-level command.

Modules:

* ``main`` -- the entry point: builds the parser from every ``cmd_*`` module, dispatches, maps errors to exit codes
* ``registry`` -- the subcommand registry, the group descriptions, ``UserError``, ``print_json``
* ``common`` -- argument checks and loaders the commands share (trials, genomes, output and trace files, ``--bus``)
* ``loop_common`` -- what the HIL loop's commands share: a node's bus, the plant's flags, a run as text
* ``outputs`` -- the shared ending of the analysis commands (files, then stdout)
* ``cmd_analyze`` -- ``rover analyze robustness|threshold-swap|threshold-sweep|behaviour``
* ``cmd_animate`` -- ``rover animate``
* ``cmd_bus`` -- ``rover bus serve|dbc``
* ``cmd_eval`` -- ``rover eval``
* ``cmd_evolve`` -- ``rover evolve``
* ``cmd_firmware`` -- ``rover firmware info|export-c|export-frames|export|emulate|run``
* ``cmd_genome`` -- ``rover genome random|pack``
* ``cmd_hil`` -- ``rover hil``
* ``cmd_plant`` -- ``rover plant run``
* ``cmd_plot`` -- ``rover plot``
* ``cmd_render`` -- ``rover render``
* ``cmd_report`` -- ``rover report``
* ``cmd_trace`` -- ``rover trace decode|stats|replay``
* ``cmd_uds`` -- ``rover uds read-did|reset|session|scan``
* ``cmd_upload`` -- ``rover upload``
* ``reproduce`` -- the paper's whole experiment as a script over the commands
"""

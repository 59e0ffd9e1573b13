"""The ``rover`` command line: one entry point, subcommands registered by ``cmd_*`` modules."""
